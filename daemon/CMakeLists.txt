vset_library(vset_daemon daemon)
target_link_libraries(vset_daemon PUBLIC vset_drivers vset_render vset_sinks vset_sim PkgConfig::SYSTEMD)
# Live adjustments copy and rewrite the config's tables (daemon/live_control.hpp).
target_link_libraries(vset_daemon PRIVATE tomlplusplus::tomlplusplus)
# The status interface (daemon/control_server.hpp): cpp-httplib's server; its JSON is nlohmann's.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
find_package(nlohmann_json REQUIRED)
target_link_libraries(vset_daemon PRIVATE PkgConfig::HTTPLIB PUBLIC nlohmann_json::nlohmann_json)
target_compile_definitions(vset_daemon PRIVATE VSET_VERSION="${PROJECT_VERSION}")

# The built-in simulated studio is the example config file itself, compiled in, so the two can
# never disagree.
set(embedded_config ${CMAKE_SOURCE_DIR}/config/examples/studio-sim.toml)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${embedded_config})
file(READ ${embedded_config} VSET_EMBEDDED_CONFIG_TEXT)
configure_file(embedded_config.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/embedded_config.cpp @ONLY)
target_sources(vset_daemon PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/embedded_config.cpp)

# The operator page (GET /), compiled in the same way: plain HTML, CSS and JS, no build step.
set(operator_page ${CMAKE_CURRENT_SOURCE_DIR}/operator_page.html)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${operator_page})
file(READ ${operator_page} VSET_OPERATOR_PAGE_TEXT)
configure_file(operator_page.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/operator_page.cpp @ONLY)
target_sources(vset_daemon PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/operator_page.cpp)

add_executable(vsetd vsetd_main.cpp)
target_link_libraries(vsetd PRIVATE vset_daemon vset_warnings)
