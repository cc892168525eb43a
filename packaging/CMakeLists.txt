# The Debian package: `cpack --config build/release/CPackConfig.cmake` (or `ninja package`) makes
# vset_<version>_<arch>.deb from these install rules. The layout is Debian's with prefix /usr
# (CPack's default for DEB): programs in /usr/bin, the units in /lib/systemd/system, the config
# in /etc/vset. tests/packaging/check_package.sh checks the result.
set(VSET_PACKAGE_MAINTAINER "vset maintainers <maintainers@users.noreply.vset.example>"
    CACHE STRING "The Maintainer field of the Debian package (name <address>)")

# The programs an operator uses; the benchmarks and tests are not shipped.
install(TARGETS vsetd vsetctl vset-sim vset-decode vset-grid RUNTIME DESTINATION bin)

# Units, the system user, and the config: a conffile (debian/conffiles), kept on upgrade.
install(FILES ${CMAKE_SOURCE_DIR}/systemd/vsetd.service ${CMAKE_SOURCE_DIR}/systemd/vsetd@.service
        DESTINATION /lib/systemd/system)
install(FILES vset.sysusers DESTINATION lib/sysusers.d RENAME vset.conf)
install(FILES ${CMAKE_SOURCE_DIR}/config/vsetd.toml DESTINATION /etc/vset)

# The default config needs no asset (its panorama is built in); the examples and the scenes with
# their assets are there to copy from.
install(FILES ${CMAKE_SOURCE_DIR}/config/examples/freed-head-v4l2loopback.toml
              ${CMAKE_SOURCE_DIR}/config/examples/ntsc-486i.toml
              ${CMAKE_SOURCE_DIR}/config/examples/sim-separate-process.toml
              ${CMAKE_SOURCE_DIR}/config/examples/studio-sim.toml
        DESTINATION share/vset/examples)
install(DIRECTORY ${CMAKE_SOURCE_DIR}/config/scenes/ DESTINATION share/vset/scenes)

# Manual pages and the changelog, gzipped without a timestamp (-n) so that builds are
# reproducible.
find_program(GZIP_PROGRAM gzip REQUIRED)
set(man_pages man8/vsetd.8 man1/vsetctl.1 man1/vset-sim.1 man1/vset-decode.1 man1/vset-grid.1)
set(gzipped)
foreach(page ${man_pages})
  get_filename_component(section_dir ${page} DIRECTORY)
  set(out ${CMAKE_CURRENT_BINARY_DIR}/man/${page}.gz)
  add_custom_command(OUTPUT ${out}
                     COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_CURRENT_BINARY_DIR}/man/${section_dir}
                     COMMAND ${GZIP_PROGRAM} -9nc ${CMAKE_CURRENT_SOURCE_DIR}/man/${page} > ${out}
                     DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/man/${page} VERBATIM)
  install(FILES ${out} DESTINATION share/man/${section_dir})
  list(APPEND gzipped ${out})
endforeach()
configure_file(changelog.in ${CMAKE_CURRENT_BINARY_DIR}/changelog @ONLY)
add_custom_command(OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/changelog.gz
                   COMMAND ${GZIP_PROGRAM} -9nc ${CMAKE_CURRENT_BINARY_DIR}/changelog > ${CMAKE_CURRENT_BINARY_DIR}/changelog.gz
                   DEPENDS ${CMAKE_CURRENT_BINARY_DIR}/changelog VERBATIM)
list(APPEND gzipped ${CMAKE_CURRENT_BINARY_DIR}/changelog.gz)
add_custom_target(package-docs ALL DEPENDS ${gzipped})
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/changelog.gz copyright ${CMAKE_SOURCE_DIR}/README.md
              ${CMAKE_SOURCE_DIR}/docs/status.md ${CMAKE_SOURCE_DIR}/docs/architecture.md
        DESTINATION share/doc/vset)

set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME vset)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_CONTACT ${VSET_PACKAGE_MAINTAINER})
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION video)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
# CPack indents the lines and turns the empty one into " .".
set(CPACK_DEBIAN_PACKAGE_DESCRIPTION
   "software virtual-set engine for broadcast studios
vsetd tracks the studio camera (FreeD, Modbus and CANopen encoders, Flock of
Birds, OpenTrackIO, USB HID trackers, a pattern grid), keys the talent off the
green screen, renders the virtual set through the tracked camera and writes
the composite and the matte to V4L2 outputs or files, field by field, as a
hardened systemd service (one per camera with vsetd@.service).

The package also has vsetctl (the daemon's status, live adjustments and
reload), vset-sim (the simulated studio), vset-decode (captured device bytes as
JSON) and vset-grid (the tracking grid as a printable image).")
# Depends: the libraries the programs link, found by dpkg-shlibdeps; systemd for the units and for
# systemd-sysusers in the postinst; procps for /bin/kill, the units' ExecReload (systemd 252 has
# no Type=notify-reload).
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_DEPENDS "systemd, procps")
set(CPACK_STRIP_FILES ON)
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA ${CMAKE_CURRENT_SOURCE_DIR}/debian/conffiles
                                       ${CMAKE_CURRENT_SOURCE_DIR}/debian/postinst
                                       ${CMAKE_CURRENT_SOURCE_DIR}/debian/prerm
                                       ${CMAKE_CURRENT_SOURCE_DIR}/debian/postrm)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
include(CPack)
