cmake_minimum_required(VERSION 3.21)
project(gea VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Header-only building blocks of GEA, the generalist embodied agent")

option(GEA_BUILD_TESTS "Build gea's tests" ${PROJECT_IS_TOP_LEVEL})
option(GEA_BUILD_EXAMPLES "Build gea's examples" ${PROJECT_IS_TOP_LEVEL})
option(GEA_BUILD_BENCHMARKS "Build gea's benchmarks" ${PROJECT_IS_TOP_LEVEL})
option(GEA_INSTALL "Generate gea's install target" ${PROJECT_IS_TOP_LEVEL})
option(GEA_NATIVE "Compile gea's own examples and benchmarks (never gea::gea) with -march=native" ON)
option(GEA_USE_CBLAS "Route gea's large products through a CBLAS library (defines GEA_USE_CBLAS on gea::gea)" OFF)

include(GNUInstallDirs)

# Eigen 5 changed its version scheme, so a versioned find_package can reject a
# good Eigen: find it unversioned and check the version here.
find_package(Eigen3 REQUIRED NO_MODULE)
if(DEFINED Eigen3_VERSION AND Eigen3_VERSION VERSION_LESS 3.4)
  message(FATAL_ERROR "gea needs Eigen >= 3.4, found ${Eigen3_VERSION}")
endif()
find_package(nlohmann_json 3.9 REQUIRED)

add_library(gea INTERFACE)
add_library(gea::gea ALIAS gea)
target_compile_features(gea INTERFACE cxx_std_17)
target_include_directories(gea INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(gea INTERFACE Eigen3::Eigen nlohmann_json::nlohmann_json)

if(GEA_USE_CBLAS)
  find_package(BLAS REQUIRED)
  target_compile_definitions(gea INTERFACE GEA_USE_CBLAS)
  target_link_libraries(gea INTERFACE BLAS::BLAS)
endif()

# gea::vision adds OpenCV for <gea/vision/preprocess.hpp>; the core never includes OpenCV.
find_package(OpenCV 4 QUIET COMPONENTS core imgproc imgcodecs)
if(OpenCV_FOUND)
  add_library(gea_vision INTERFACE)
  add_library(gea::vision ALIAS gea_vision)
  set_target_properties(gea_vision PROPERTIES EXPORT_NAME vision)
  target_link_libraries(gea_vision INTERFACE gea ${OpenCV_LIBS})
  target_include_directories(gea_vision INTERFACE ${OpenCV_INCLUDE_DIRS})
endif()

# ---- Optional data-format targets (include/gea/data/) ----------------------
# gea::hdf5 adds HDF5's C API for <gea/data/hdf5.hpp>; gea::tfrecord adds zlib
# for the TFRecord headers (<gea/data/tfrecord.hpp> and the RLDS / Android
# Control readers on top of it), which read GZIP-compressed files as well.
# Each is defined only when its package is found; the core never includes them.
# HDF5 is found by its header and library rather than FindHDF5, which needs the
# C language enabled in gea's project and in every consumer's.
find_path(GEA_HDF5_INCLUDE_DIR hdf5.h PATH_SUFFIXES hdf5/serial hdf5)
find_library(GEA_HDF5_LIBRARY NAMES hdf5_serial hdf5 PATH_SUFFIXES hdf5/serial)
if(GEA_HDF5_INCLUDE_DIR AND GEA_HDF5_LIBRARY)
  add_library(gea_hdf5 INTERFACE)
  add_library(gea::hdf5 ALIAS gea_hdf5)
  set_target_properties(gea_hdf5 PROPERTIES EXPORT_NAME hdf5)
  target_link_libraries(gea_hdf5 INTERFACE gea ${GEA_HDF5_LIBRARY})
  target_include_directories(gea_hdf5 INTERFACE ${GEA_HDF5_INCLUDE_DIR})
endif()
find_package(ZLIB QUIET)
if(ZLIB_FOUND)
  add_library(gea_tfrecord INTERFACE)
  add_library(gea::tfrecord ALIAS gea_tfrecord)
  set_target_properties(gea_tfrecord PROPERTIES EXPORT_NAME tfrecord)
  target_link_libraries(gea_tfrecord INTERFACE gea ZLIB::ZLIB)
endif()
# ---- end of the optional data-format targets --------------------------------

# gea::mpi adds MPI for <gea/distributed/mpi.hpp>; the core never includes MPI. gea
# calls MPI's C API, found through the CXX component (FindMPI searches only
# enabled languages and gea enables CXX alone) without the old C++ bindings.
set(MPI_CXX_SKIP_MPICXX ON)
find_package(MPI QUIET COMPONENTS CXX)
set(GEA_HAVE_MPI ${MPI_CXX_FOUND})
if(GEA_HAVE_MPI)
  add_library(gea_mpi INTERFACE)
  add_library(gea::mpi ALIAS gea_mpi)
  set_target_properties(gea_mpi PROPERTIES EXPORT_NAME mpi)
  target_link_libraries(gea_mpi INTERFACE gea MPI::MPI_CXX)
  # For gea's own mpirun tests: Open MPI needs leave to run as root (CI) and to
  # start more ranks than there are cores; the variables are harmless to
  # other MPIs. Under AddressSanitizer, leak reports would be
  # Open MPI's own allocations kept until exit, so only leak checking is off.
  set(GEA_MPIRUN_ENV OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
                     OMPI_MCA_rmaps_base_oversubscribe=1
                     ASAN_OPTIONS=detect_leaks=0)
  # A program linked with MPI and started without mpirun is an MPI singleton:
  # MPI_Init still loads Open MPI's components, whose allocations outlive
  # MPI_Finalize in the same way, so its CTest runs get the same leave.
  # gea's own code is leak-checked by the unit tests, which do not link MPI.
  set(GEA_MPI_SINGLETON_ENV ASAN_OPTIONS=detect_leaks=0)
endif()

if(GEA_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(GEA_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(GEA_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()

# The targets, exported from the build tree as well: a sibling project can use
# this build without installing it (-Dgea_DIR=<this build directory>).
set(gea_targets gea)
if(TARGET gea_vision)
  list(APPEND gea_targets gea_vision)
endif()
foreach(optional IN ITEMS gea_hdf5 gea_tfrecord)  # the optional data-format targets
  if(TARGET ${optional})
    list(APPEND gea_targets ${optional})
  endif()
endforeach()
if(TARGET gea_mpi)
  list(APPEND gea_targets gea_mpi)
endif()
include(CMakePackageConfigHelpers)
export(TARGETS ${gea_targets} NAMESPACE gea:: FILE ${CMAKE_CURRENT_BINARY_DIR}/geaTargets.cmake)
configure_package_config_file(cmake/geaConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/geaConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_DATADIR}/cmake/gea)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/geaConfigVersion.cmake
  COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)

if(GEA_INSTALL)
  install(DIRECTORY include/gea DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  install(FILES data/domains.json DESTINATION ${CMAKE_INSTALL_DATADIR}/gea)
  install(TARGETS ${gea_targets} EXPORT geaTargets)
  set(GEA_CMAKE_DIR ${CMAKE_INSTALL_DATADIR}/cmake/gea)
  install(EXPORT geaTargets NAMESPACE gea:: DESTINATION ${GEA_CMAKE_DIR})
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/geaConfig.cmake
                ${CMAKE_CURRENT_BINARY_DIR}/geaConfigVersion.cmake
          DESTINATION ${GEA_CMAKE_DIR})
endif()
