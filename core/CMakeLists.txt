vset_library(vset_core core)
target_link_libraries(vset_core PUBLIC ${OpenCV_LIBS} Threads::Threads)
target_include_directories(vset_core SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
