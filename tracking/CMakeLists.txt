vset_library(vset_tracking tracking)
target_link_libraries(vset_tracking PUBLIC vset_core vset_config glm::glm)
