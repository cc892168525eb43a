vset_library(vset_config config)
target_link_libraries(vset_config PUBLIC vset_core PRIVATE tomlplusplus::tomlplusplus)
