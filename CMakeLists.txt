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

# The optional targets gea::vision, gea::hdf5, gea::tfrecord and gea::mpi
# (cmake/geaComponents.cmake says what each needs), each defined when its
# dependency is found. The core never includes an optional library.
include(${CMAKE_CURRENT_SOURCE_DIR}/cmake/geaComponents.cmake)
set(GEA_COMPONENTS vision hdf5 tfrecord mpi)
set(GEA_BUILT_COMPONENTS "")
function(gea_add_optional_target component)
  gea_find_component(${component} found link reason)
  if(NOT found)
    message(STATUS "gea: ${reason}, so it is left out")
    return()
  endif()
  add_library(gea_${component} INTERFACE)
  add_library(gea::${component} ALIAS gea_${component})
  set_target_properties(gea_${component} PROPERTIES EXPORT_NAME ${component})
  target_link_libraries(gea_${component} INTERFACE gea ${link})
  set(GEA_BUILT_COMPONENTS ${GEA_BUILT_COMPONENTS} ${component} PARENT_SCOPE)
endfunction()
foreach(component IN LISTS GEA_COMPONENTS)
  gea_add_optional_target(${component})
endforeach()
list(TRANSFORM GEA_BUILT_COMPONENTS PREPEND "gea::" OUTPUT_VARIABLE gea_built_targets)
list(JOIN gea_built_targets " " gea_built_targets)
if(NOT gea_built_targets)
  set(gea_built_targets none)
endif()
message(STATUS "gea: optional targets defined: ${gea_built_targets}")

if(TARGET gea_mpi)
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

# The package: geaTargets.cmake holds gea::gea and gea-<component>-targets.cmake
# each optional target, which geaConfig.cmake loads only when the component's
# dependency is found on the consumer's machine (not geaTargets-<component>:
# geaTargets.cmake loads every geaTargets-*.cmake as a per-configuration
# file). The same files are written into the build tree, so a sibling project
# can use this build without installing it (-Dgea_DIR=<this build directory>).
include(CMakePackageConfigHelpers)
set(GEA_CMAKE_DIR ${CMAKE_INSTALL_DATADIR}/cmake/gea)
export(TARGETS gea NAMESPACE gea:: FILE ${CMAKE_CURRENT_BINARY_DIR}/geaTargets.cmake)
foreach(component IN LISTS GEA_BUILT_COMPONENTS)
  export(TARGETS gea_${component} NAMESPACE gea::
         FILE ${CMAKE_CURRENT_BINARY_DIR}/gea-${component}-targets.cmake)
endforeach()
configure_package_config_file(cmake/geaConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/geaConfig.cmake
  INSTALL_DESTINATION ${GEA_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/geaConfigVersion.cmake
  COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
set(gea_package_modules cmake/geaComponents.cmake cmake/FindgeaHDF5.cmake)
foreach(module IN LISTS gea_package_modules)
  configure_file(${module} ${CMAKE_CURRENT_BINARY_DIR} COPYONLY)
endforeach()

if(GEA_INSTALL)
  install(DIRECTORY include/gea DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  install(FILES data/domains.json DESTINATION ${CMAKE_INSTALL_DATADIR}/gea)
  install(TARGETS gea EXPORT geaTargets)
  install(EXPORT geaTargets NAMESPACE gea:: DESTINATION ${GEA_CMAKE_DIR})
  foreach(component IN LISTS GEA_BUILT_COMPONENTS)
    install(TARGETS gea_${component} EXPORT gea-${component}-targets)
    install(EXPORT gea-${component}-targets NAMESPACE gea:: DESTINATION ${GEA_CMAKE_DIR})
  endforeach()
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/geaConfig.cmake
                ${CMAKE_CURRENT_BINARY_DIR}/geaConfigVersion.cmake
                ${gea_package_modules}
          DESTINATION ${GEA_CMAKE_DIR})
endif()
