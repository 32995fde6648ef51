# qpik's compiled control step (qpik/_core/*.cpp) as the extension module qpik._compiled.
# Built by scikit-build-core (pyproject.toml); Pinocchio, Coal, Eigen and urdfdom come
# from the cmeel wheels of the build environment, nanobind from its wheel.
cmake_minimum_required(VERSION 3.18...3.30)
project(qpik LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# QPIK_PREBUILT_MODULE: install this already compiled qpik._compiled instead of compiling
# the sources. tests/test_packaging.py packs the module that the editable install compiled
# from these sources (in pip's isolated build) to check what a wheel carries and that it
# runs installed, without a second full build of the same sources.
set(QPIK_PREBUILT_MODULE "" CACHE FILEPATH "an already compiled qpik._compiled to install")
if(QPIK_PREBUILT_MODULE)
  if(NOT EXISTS "${QPIK_PREBUILT_MODULE}")
    message(FATAL_ERROR "qpik: QPIK_PREBUILT_MODULE=${QPIK_PREBUILT_MODULE} does not exist")
  endif()
  install(FILES "${QPIK_PREBUILT_MODULE}" DESTINATION qpik)
else()
  find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)

  # The cmeel prefix (<site-packages>/cmeel.prefix) holds the CMake configs of Pinocchio and
  # its dependencies; `python -m cmeel cmake` prints it, also inside pip's isolated build.
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
    OUTPUT_VARIABLE CMEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE
    ERROR_QUIET RESULT_VARIABLE _cmeel_rc)
  if(NOT _cmeel_rc EQUAL 0 OR NOT IS_DIRECTORY "${CMEEL_PREFIX}")
    message(FATAL_ERROR "qpik: `python -m cmeel cmake` failed; the build needs the cmeel "
                        "wheels listed in pyproject.toml's [build-system] requires")
  endif()
  list(PREPEND CMAKE_PREFIX_PATH "${CMEEL_PREFIX}")

  find_package(pinocchio 4.1.0 EXACT REQUIRED)
  find_package(nanobind CONFIG REQUIRED)
  # Boost.Python only to take a Python pinocchio.Data's C++ object (Robot::share_data).
  set(Boost_PYTHON_VERSION ${Python_VERSION_MAJOR}.${Python_VERSION_MINOR})
  set(Boost_USE_DEBUG_RUNTIME OFF)
  find_package(boost_python 1.90.0 EXACT CONFIG REQUIRED)

  # Every C++ file of qpik/_core is a part of the module: a new task type's own file (it
  # registers itself, tasks.hpp: QPIK_REGISTER_TASK) needs no line here.
  file(GLOB QPIK_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/qpik/_core/*.cpp")
  nanobind_add_module(_compiled NB_STATIC NOMINSIZE ${QPIK_SOURCES})
  target_compile_options(_compiled PRIVATE -Wall -Wextra)
  target_link_libraries(_compiled PRIVATE pinocchio::pinocchio_parsers
                        pinocchio::pinocchio_collision Boost::python)
  # Find libpinocchio and friends in the installed environment's cmeel prefix, beside
  # site-packages/qpik, without LD_LIBRARY_PATH.
  set_target_properties(_compiled PROPERTIES
    INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib"
    BUILD_WITH_INSTALL_RPATH ON)
  target_compile_definitions(_compiled PRIVATE QPIK_PINOCCHIO_VERSION="${pinocchio_VERSION}")

  install(TARGETS _compiled LIBRARY DESTINATION qpik)
endif()

install(DIRECTORY robots/ DESTINATION qpik/_data/robots)
install(DIRECTORY tasks/ DESTINATION qpik/_data/tasks)
install(DIRECTORY viz/ DESTINATION qpik/_data/viz)
