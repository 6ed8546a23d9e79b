# Installation of the gateway machine: programs, dashboard, configuration examples, systemd units,
# sysusers and udev files, documentation. Included at the end of the top-level CMakeLists.txt,
# when every target exists. See docs/deploy.md.
#
#   cmake --install build --prefix /usr                       # a Debian gateway: /usr/bin, /etc/feeder
#   DESTDIR=/tmp/stage cmake --install build --prefix /usr    # the same tree under /tmp/stage
#   cmake --install build --prefix /usr --component feeder    # without feeder-sim and feeder-sitl
#
# Components: `feeder` (what a gateway runs) and `sim` (the simulator tools, which also need the
# Ceres runtime libraries). Directories follow GNUInstallDirs; with the prefix /usr its
# sysconfdir is /etc (not /usr/etc), and the units then name /usr/bin/... and /etc/feeder/....
include(GNUInstallDirs)

set(FEEDER_SYSTEMD_UNITDIR "lib/systemd/system" CACHE STRING
    "systemd system unit folder, relative to the install prefix (or absolute)")
set(FEEDER_SYSUSERSDIR "lib/sysusers.d" CACHE STRING
    "sysusers.d folder, relative to the install prefix (or absolute)")
set(FEEDER_UDEVRULESDIR "lib/udev/rules.d" CACHE STRING
    "udev rules folder, relative to the install prefix (or absolute)")

# ---- programs ----------------------------------------------------------------------------------
foreach(_feeder_exe feeder-gateway feeder-bridge feederctl)
  if(TARGET ${_feeder_exe})
    install(TARGETS ${_feeder_exe} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT feeder)
  endif()
endforeach()
# feeder-backup: a consistent copy of gateway.db while the gateway runs (needs the sqlite3 program)
install(PROGRAMS ${CMAKE_SOURCE_DIR}/deploy/feeder-backup.sh DESTINATION ${CMAKE_INSTALL_BINDIR}
        RENAME feeder-backup COMPONENT feeder)
foreach(_feeder_exe feeder-sim feeder-sitl)
  if(TARGET ${_feeder_exe})
    install(TARGETS ${_feeder_exe} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT sim)
  endif()
endforeach()

# ---- documentation -----------------------------------------------------------------------------
install(FILES ${CMAKE_SOURCE_DIR}/README.md ${CMAKE_SOURCE_DIR}/docs/deploy.md
        DESTINATION ${CMAKE_INSTALL_DOCDIR} COMPONENT feeder)
install(FILES ${CMAKE_SOURCE_DIR}/config/README.md DESTINATION ${CMAKE_INSTALL_DOCDIR}
        RENAME config.md COMPONENT feeder)
install(FILES ${CMAKE_SOURCE_DIR}/gateway/dds/README.md DESTINATION ${CMAKE_INSTALL_DOCDIR}
        RENAME dds.md COMPONENT feeder)
install(FILES ${CMAKE_BINARY_DIR}/generated/protocol/register-map.md DESTINATION ${CMAKE_INSTALL_DOCDIR}
        COMPONENT feeder OPTIONAL)

# ---- units, configuration, sysusers, udev: made at install time ------------------------------
# The units name installed paths (ExecStart=/usr/bin/feeder-gateway, /etc/feeder/...), so they are
# made from deploy/systemd/*.in with configure_file() when the prefix is known: at install time,
# because `cmake --install build --prefix /usr` may give another prefix than the configured
# CMAKE_INSTALL_PREFIX, and paths made at configure time would then name the wrong tree. The
# full directories are computed from that prefix with GNUInstallDirs' rules (/usr -> /etc,
# /opt/<pkg> -> /etc/opt/<pkg>), into the @CMAKE_INSTALL_FULL_<dir>@ the .in files use.
install(CODE "
set(FEEDER_DEPLOY_SRC \"${CMAKE_SOURCE_DIR}/deploy\")
set(FEEDER_FARM_EXAMPLE \"${CMAKE_SOURCE_DIR}/config/farm-example.json\")
set(FEEDER_WEB_DIST \"${CMAKE_SOURCE_DIR}/web/dist\")
set(FEEDER_REL_BINDIR \"${CMAKE_INSTALL_BINDIR}\")
set(FEEDER_REL_SYSCONFDIR \"${CMAKE_INSTALL_SYSCONFDIR}\")
set(FEEDER_REL_DATADIR \"${CMAKE_INSTALL_DATADIR}\")
set(FEEDER_REL_DOCDIR \"${CMAKE_INSTALL_DOCDIR}\")
set(FEEDER_REL_UNITDIR \"${FEEDER_SYSTEMD_UNITDIR}\")
set(FEEDER_REL_SYSUSERSDIR \"${FEEDER_SYSUSERSDIR}\")
set(FEEDER_REL_UDEVRULESDIR \"${FEEDER_UDEVRULESDIR}\")
" COMPONENT feeder)
install(CODE [==[
# GNUInstallDirs' CMAKE_INSTALL_FULL_<dir> for the prefix of this install.
function(feeder_full_dir out rel kind)
  if(IS_ABSOLUTE "${rel}")
    set(full "${rel}")
  elseif(kind STREQUAL "system" AND CMAKE_INSTALL_PREFIX MATCHES "^/usr/?$")
    set(full "/${rel}")
  elseif(kind STREQUAL "system" AND CMAKE_INSTALL_PREFIX MATCHES "^/opt/(.*)")
    set(full "/${rel}${CMAKE_INSTALL_PREFIX}")
  elseif(CMAKE_INSTALL_PREFIX STREQUAL "/")
    set(full "/${rel}")
  else()
    set(full "${CMAKE_INSTALL_PREFIX}/${rel}")
  endif()
  string(REGEX REPLACE "/+$" "" full "${full}")
  set(${out} "${full}" PARENT_SCOPE)
endfunction()
feeder_full_dir(CMAKE_INSTALL_FULL_BINDIR "${FEEDER_REL_BINDIR}" "")
feeder_full_dir(CMAKE_INSTALL_FULL_SYSCONFDIR "${FEEDER_REL_SYSCONFDIR}" "system")
feeder_full_dir(CMAKE_INSTALL_FULL_DATADIR "${FEEDER_REL_DATADIR}" "")
feeder_full_dir(CMAKE_INSTALL_FULL_DOCDIR "${FEEDER_REL_DOCDIR}" "")
feeder_full_dir(FEEDER_FULL_UNITDIR "${FEEDER_REL_UNITDIR}" "")
feeder_full_dir(FEEDER_FULL_SYSUSERSDIR "${FEEDER_REL_SYSUSERSDIR}" "")
feeder_full_dir(FEEDER_FULL_UDEVRULESDIR "${FEEDER_REL_UDEVRULESDIR}" "")
set(feeder_etc "${CMAKE_INSTALL_FULL_SYSCONFDIR}/feeder")
set(feeder_read OWNER_READ OWNER_WRITE GROUP_READ WORLD_READ)

# systemd units, for this prefix; made in a temporary folder, not in the build tree, so that a
# `sudo cmake --install` leaves nothing owned by root there
if(DEFINED ENV{TMPDIR} AND IS_DIRECTORY "$ENV{TMPDIR}")
  set(stage "$ENV{TMPDIR}")
else()
  set(stage "/tmp")
endif()
string(RANDOM LENGTH 12 stage_id)
set(stage "${stage}/feeder-units-${stage_id}")
file(GLOB unit_templates "${FEEDER_DEPLOY_SRC}/systemd/*.in")
set(units "")
foreach(in IN LISTS unit_templates)
  get_filename_component(name "${in}" NAME)
  string(REGEX REPLACE "\\.in$" "" name "${name}")
  configure_file("${in}" "${stage}/${name}" @ONLY)
  list(APPEND units "${stage}/${name}")
endforeach()
file(INSTALL ${units} DESTINATION "${FEEDER_FULL_UNITDIR}" PERMISSIONS ${feeder_read})
file(REMOVE_RECURSE "${stage}")
file(INSTALL "${FEEDER_DEPLOY_SRC}/sysusers.d/feeder.conf" DESTINATION "${FEEDER_FULL_SYSUSERSDIR}"
     PERMISSIONS ${feeder_read})
file(INSTALL "${FEEDER_DEPLOY_SRC}/udev/99-feeder-rs485.rules" DESTINATION "${FEEDER_FULL_UDEVRULESDIR}"
     PERMISSIONS ${feeder_read})

# configuration: examples always (they are ours); cyclonedds.xml only if it is not there or unchanged,
# so that an update does not undo a local edit (the new one then goes beside it as .dist)
file(INSTALL "${FEEDER_DEPLOY_SRC}/bridge-ttyUSB0.env.example" "${FEEDER_DEPLOY_SRC}/gateway.env.example"
     DESTINATION "${feeder_etc}" PERMISSIONS ${feeder_read})
file(INSTALL "${FEEDER_FARM_EXAMPLE}" DESTINATION "${feeder_etc}" RENAME farm.json.example PERMISSIONS ${feeder_read})
set(dds_xml "$ENV{DESTDIR}${feeder_etc}/cyclonedds.xml")
set(dds_name cyclonedds.xml)
if(EXISTS "${dds_xml}")
  file(SHA256 "${dds_xml}" have)
  file(SHA256 "${FEEDER_DEPLOY_SRC}/cyclonedds.xml" ship)
  if(NOT have STREQUAL ship)
    set(dds_name cyclonedds.xml.dist)
    message(STATUS "Keeping the edited ${dds_xml}; this version's is ${dds_name} beside it")
  endif()
endif()
file(INSTALL "${FEEDER_DEPLOY_SRC}/cyclonedds.xml" DESTINATION "${feeder_etc}" RENAME ${dds_name}
     PERMISSIONS ${feeder_read})

# the dashboard's files carry content hashes in their names: drop the previous build's before
# install(DIRECTORY ... OPTIONAL) copies the new one, so old bundles do not pile up
if(IS_DIRECTORY "${FEEDER_WEB_DIST}")
  file(REMOVE_RECURSE "$ENV{DESTDIR}${CMAKE_INSTALL_FULL_DATADIR}/feeder/web")
else()
  message(STATUS "web/dist not built (cd web && npm ci && npm run build): the dashboard is not installed")
endif()
]==] COMPONENT feeder)

# ---- dashboard: web/dist, made by `npm ci && npm run build` in web/ (not by this build) ---------
# After the install-time code above, which removes the previous copy. OPTIONAL: a machine without node installs the rest; the gateway then serves the API only.
install(DIRECTORY ${CMAKE_SOURCE_DIR}/web/dist/ DESTINATION ${CMAKE_INSTALL_DATADIR}/feeder/web
        COMPONENT feeder OPTIONAL)

# ---- test --------------------------------------------------------------------------------------
if(FEEDER_TESTS)
  # Installs this build with the prefix /usr into a temporary DESTDIR and checks the installed
  # units against the tree: every path they name exists, and systemd-analyze verify passes.
  add_test(NAME deploy_check_install
    COMMAND ${CMAKE_COMMAND} -E env CMAKE=${CMAKE_COMMAND}
            ${CMAKE_SOURCE_DIR}/tests/deploy/check_install.sh ${CMAKE_BINARY_DIR} ${CMAKE_SOURCE_DIR})
  set_tests_properties(deploy_check_install PROPERTIES LABELS functional TIMEOUT 300)
endif()
