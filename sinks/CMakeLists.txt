vset_library(vset_sinks sinks)
target_link_libraries(vset_sinks PUBLIC vset_core vset_config)
# The tracking outputs (FreeD, OpenTrackIO) reuse the drivers' codecs and transports.
target_link_libraries(vset_sinks PUBLIC vset_drivers)
