# `cmake --install BUILD --prefix P`: the command-line tool in P/bin, libatracer.so
# in P/lib, the public headers in P/include/atracer, the CMake package in
# P/lib/cmake/atracer and, when built, the Python package in
# P/lib/python3/dist-packages/atracer.
include(CMakePackageConfigHelpers)

install(TARGETS atracer RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS atracer_api EXPORT atracerTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
# The public headers: the umbrella and the plain-data headers it includes.
set(_src ${PROJECT_SOURCE_DIR}/src/atracer)
install(FILES ${_src}/atracer.h ${PROJECT_BINARY_DIR}/src/include/atracer/version.h
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/atracer)
install(FILES ${_src}/accel/config.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/atracer/accel)
install(FILES ${_src}/core/ray.h ${_src}/core/vec.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/atracer/core)
install(FILES ${_src}/util/error.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/atracer/util)

set(ATRACER_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/atracer)
set(ATRACER_PYTHON_INSTALL_DIR lib/python3/dist-packages)
if(embree_FOUND)
  set(ATRACER_PKG_HAS_EMBREE TRUE)
else()
  set(ATRACER_PKG_HAS_EMBREE FALSE)
endif()
if(TARGET atracer_python)
  set(ATRACER_PKG_HAS_PYTHON TRUE)
else()
  set(ATRACER_PKG_HAS_PYTHON FALSE)
endif()
install(EXPORT atracerTargets NAMESPACE atracer:: DESTINATION ${ATRACER_CMAKE_DIR})
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/atracerConfig.cmake.in
  ${PROJECT_BINARY_DIR}/atracerConfig.cmake
  INSTALL_DESTINATION ${ATRACER_CMAKE_DIR}
  PATH_VARS CMAKE_INSTALL_INCLUDEDIR ATRACER_PYTHON_INSTALL_DIR)
write_basic_package_version_file(${PROJECT_BINARY_DIR}/atracerConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/atracerConfig.cmake ${PROJECT_BINARY_DIR}/atracerConfigVersion.cmake
  DESTINATION ${ATRACER_CMAKE_DIR})
