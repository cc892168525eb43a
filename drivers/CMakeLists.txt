vset_library(vset_drivers drivers)
target_link_libraries(vset_drivers PUBLIC vset_tracking vset_config)
target_include_directories(vset_drivers SYSTEM PUBLIC ${Boost_INCLUDE_DIRS})
target_link_libraries(vset_drivers PUBLIC Threads::Threads)
# OpenTrackIO's JSON and CBOR payloads.
find_package(nlohmann_json REQUIRED)
target_link_libraries(vset_drivers PRIVATE nlohmann_json::nlohmann_json)
# Modbus RTU and TCP encoder heads (and the simulated Modbus server in sim/).
pkg_check_modules(MODBUS REQUIRED IMPORTED_TARGET libmodbus)
target_link_libraries(vset_drivers PUBLIC PkgConfig::MODBUS)
# USB HID trackers through hidraw.
pkg_check_modules(HIDAPI REQUIRED IMPORTED_TARGET hidapi-hidraw)
target_link_libraries(vset_drivers PRIVATE PkgConfig::HIDAPI)
