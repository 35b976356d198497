# What find_package(gea) answers for each kind of request, checked without
# compiling anything. Run it with every optional package turned off
# (-DCMAKE_DISABLE_FIND_PACKAGE_OpenCV=ON, ..._geaHDF5, ..._ZLIB, ..._MPI) and
#   -DCMAKE_PREFIX_PATH=<gea install prefix>   gea built with every component
#   -Dgea_DIR=<gea build directory> -DGEA_PACKAGE_BUILT_WITHOUT=ON
#                                              gea built with none
# The configure fails, saying which, when an answer is wrong.
cmake_minimum_required(VERSION 3.21)
project(gea_package NONE)
option(GEA_PACKAGE_BUILT_WITHOUT "gea was built without its optional components" OFF)

set(failures "")
macro(fail text)
  list(APPEND failures "${text}")
endmacro()
# The reason a component is not there, as geaConfig.cmake words it.
if(GEA_PACKAGE_BUILT_WITHOUT)
  set(vision_reason "gea was built without gea::vision")
  set(hdf5_reason "gea was built without gea::hdf5")
else()
  set(vision_reason "gea::vision needs OpenCV 4 with core, imgproc and imgcodecs (Debian package libopencv-dev), but CMAKE_DISABLE_FIND_PACKAGE_OpenCV is set")
  set(hdf5_reason "gea::hdf5 needs HDF5's C library, hdf5.h and libhdf5 (Debian package libhdf5-dev), but CMAKE_DISABLE_FIND_PACKAGE_geaHDF5 is set")
endif()

# Nothing asked: gea::gea alone, and no optional target.
find_package(gea CONFIG QUIET)
if(NOT gea_FOUND OR NOT TARGET gea::gea)
  fail("find_package(gea) did not give gea::gea")
endif()
foreach(component IN ITEMS vision hdf5 tfrecord mpi)
  if(TARGET gea::${component})
    fail("find_package(gea) defined gea::${component} without its dependency")
  endif()
endforeach()

# An optional component that cannot be loaded leaves gea found.
find_package(gea CONFIG QUIET OPTIONAL_COMPONENTS vision)
if(NOT gea_FOUND OR gea_vision_FOUND)
  fail("OPTIONAL_COMPONENTS vision: gea_FOUND is ${gea_FOUND}, gea_vision_FOUND ${gea_vision_FOUND}")
endif()

# A required one makes gea not found, with every reason in the message.
find_package(gea CONFIG QUIET COMPONENTS vision hdf5)
if(gea_FOUND OR gea_vision_FOUND OR gea_hdf5_FOUND)
  fail("COMPONENTS vision hdf5: gea_FOUND is ${gea_FOUND}, gea_vision_FOUND ${gea_vision_FOUND}")
endif()
foreach(component IN ITEMS vision hdf5)
  string(FIND "${gea_NOT_FOUND_MESSAGE}" "${${component}_reason}" at)
  if(at EQUAL -1)
    fail("COMPONENTS vision hdf5: the message lacks \"${${component}_reason}\": \"${gea_NOT_FOUND_MESSAGE}\"")
  endif()
endforeach()

# A name gea does not have.
find_package(gea CONFIG QUIET COMPONENTS visoin)
string(FIND "${gea_NOT_FOUND_MESSAGE}" "gea has no component visoin (its components: vision hdf5 tfrecord mpi)" at)
if(gea_FOUND OR at EQUAL -1)
  fail("COMPONENTS visoin: gea_FOUND is ${gea_FOUND}, the message \"${gea_NOT_FOUND_MESSAGE}\"")
endif()

if(failures)
  list(JOIN failures "\n  " failures)
  message(FATAL_ERROR "gea_package:\n  ${failures}")
endif()
message(STATUS "gea_package: every answer as expected")
