vset_library(vset_tracking tracking)
find_package(OpenCV REQUIRED COMPONENTS aruco calib3d)
find_package(Eigen3 REQUIRED)
target_link_libraries(vset_tracking PUBLIC vset_core vset_config glm::glm opencv_aruco opencv_calib3d
                      PRIVATE Eigen3::Eigen)
