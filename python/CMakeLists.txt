# The Python module: package atracer (python/atracer/__init__.py) around the
# extension atracer._atracer, built for Debian's /usr/bin/python3. In the build
# tree the package is BUILD/python/atracer, so PYTHONPATH=BUILD/python works;
# installed it is P/lib/python3/dist-packages/atracer.
pybind11_add_module(atracer_python MODULE NO_EXTRAS atracer_module.cpp animation_binding.cpp ${PROJECT_SOURCE_DIR}/src/atracer/api/structure.cpp
  ${PROJECT_SOURCE_DIR}/src/atracer/api/animation.cpp)
set_target_properties(atracer_python PROPERTIES OUTPUT_NAME _atracer
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/atracer)
target_link_libraries(atracer_python PRIVATE atracer_lib)
configure_file(atracer/__init__.py ${CMAKE_CURRENT_BINARY_DIR}/atracer/__init__.py COPYONLY)
install(TARGETS atracer_python LIBRARY DESTINATION lib/python3/dist-packages/atracer)
install(FILES atracer/__init__.py DESTINATION lib/python3/dist-packages/atracer)
message(STATUS "atracer: building the Python module for ${Python_EXECUTABLE} (pybind11 ${pybind11_VERSION})")
