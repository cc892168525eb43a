vset_library(vset_render render)
find_package(OpenCV REQUIRED COMPONENTS imgcodecs)
# The polygonal set (render/gltf_set): glTF 2.0 loading and Embree ray tracing.
find_package(embree 3.13 REQUIRED)
find_package(TinyGLTF REQUIRED)
target_link_libraries(vset_render PUBLIC vset_tracking vset_config opencv_imgcodecs PRIVATE embree TinyGLTF::TinyGLTF)
