vset_library(vset_tracking tracking)
target_link_libraries(vset_tracking PUBLIC vset_core glm::glm)
