# gea's optional components and what each one needs. gea's own build reads
# this file to define the targets gea::<component>, and the installed
# geaConfig.cmake reads the same file to find the dependencies again on the
# consumer's machine, so the two can never disagree about a dependency.
#
#   vision    gea::vision    OpenCV 4, for <gea/vision/preprocess.hpp>
#   hdf5      gea::hdf5      HDF5's C library, for <gea/data/hdf5.hpp>
#   tfrecord  gea::tfrecord  zlib, for <gea/data/tfrecord.hpp> and the readers
#                            built on it (GZIP-compressed TFRecord files)
#   mpi       gea::mpi       MPI's C API, for <gea/distributed/mpi.hpp>
#
# GEA_COMPONENTS in CMakeLists.txt lists them; gea::gea needs none of them.
# Each dependency is linked as an imported target, so no path of the machine
# that built gea enters the exported files.

# gea_find_component(<component> <found-var> <link-var> <reason-var>)
# Finds the dependency of <component> quietly. Sets <found-var> to TRUE or
# FALSE, <link-var> to the imported targets gea::<component> links, and, when
# not found, <reason-var> to a sentence naming what is missing and the
# Debian package that provides it.
function(gea_find_component component found_var link_var reason_var)
  # <component>_package: the find_package() arguments; _link: the imported
  # targets they define; _what: the dependency and its Debian package (no
  # semicolon: the text travels in CMake lists).
  set(vision_package OpenCV 4 COMPONENTS core imgproc imgcodecs)
  set(vision_link opencv_core opencv_imgproc opencv_imgcodecs)
  set(vision_what "OpenCV 4 with core, imgproc and imgcodecs (Debian package libopencv-dev)")
  # FindgeaHDF5.cmake, next to this file, says why not CMake's FindHDF5.
  set(hdf5_package geaHDF5 MODULE)
  set(hdf5_link geaHDF5::hdf5)
  set(hdf5_what "HDF5's C library, hdf5.h and libhdf5 (Debian package libhdf5-dev)")
  set(tfrecord_package ZLIB)
  set(tfrecord_link ZLIB::ZLIB)
  set(tfrecord_what "zlib (Debian package zlib1g-dev)")
  # gea calls MPI's C API, found through the CXX component (FindMPI searches
  # only enabled languages, and gea enables CXX alone) without the old C++
  # bindings.
  set(mpi_package MPI COMPONENTS CXX)
  set(mpi_link MPI::MPI_CXX)
  set(mpi_what "MPI's C API (Debian package libopenmpi-dev)")
  set(MPI_CXX_SKIP_MPICXX ON)

  set(${found_var} FALSE PARENT_SCOPE)
  set(${link_var} "" PARENT_SCOPE)
  set(${reason_var} "" PARENT_SCOPE)
  if(NOT DEFINED ${component}_package)
    message(FATAL_ERROR "gea_find_component(): no component ${component} in cmake/geaComponents.cmake")
  endif()

  list(GET ${component}_package 0 package)
  list(PREPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_FUNCTION_LIST_DIR}")
  find_package(${${component}_package} QUIET)
  set(found ${${package}_FOUND})
  foreach(target IN LISTS ${component}_link)
    if(NOT TARGET ${target})
      set(found FALSE)
    endif()
  endforeach()
  if(found)
    set(${found_var} TRUE PARENT_SCOPE)
    set(${link_var} ${${component}_link} PARENT_SCOPE)
  else()
    set(needs "gea::${component} needs ${${component}_what}")
    if(CMAKE_DISABLE_FIND_PACKAGE_${package})
      set(${reason_var} "${needs}, but CMAKE_DISABLE_FIND_PACKAGE_${package} is set" PARENT_SCOPE)
    else()
      set(${reason_var} "${needs}, which was not found" PARENT_SCOPE)
    endif()
  endif()
endfunction()
