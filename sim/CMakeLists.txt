vset_library(vset_sim sim)
# The simulator needs FreeD encoding and the lens model (drivers -> tracking -> config -> core), and
# render for the light field it captures (render/light_field.hpp: the images and their index).
target_link_libraries(vset_sim PUBLIC vset_drivers vset_render)
add_executable(vset-sim vset_sim_main.cpp)
find_package(OpenCV REQUIRED COMPONENTS imgcodecs)
target_link_libraries(vset-sim PRIVATE vset_sim opencv_imgcodecs vset_warnings)
# The renderer's per-row loops are written to vectorise; sqrt never sees a negative argument there,
# so errno handling only blocks vectorisation; nothing enables FP traps, and assuming none lets GCC
# if-convert the min/max selects. Neither option changes a result.
set_source_files_properties(synthetic_camera.cpp PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno;-fno-trapping-math")
