# One Catch2 executable per component folder tests/<component>/, all .cpp in it.
# Without Catch2 they are left out, and so are the mpirun tests; the checks
# that need no Catch2 (headers_alone, tree_layout, the examples' runs) remain.
# gea's CI makes Catch2 required (CMAKE_REQUIRE_FIND_PACKAGE_Catch2 in
# tools/check.sh), so a missing Catch2 cannot pass it unnoticed.
find_package(Catch2 2 QUIET)
if(NOT Catch2_FOUND)
  message(STATUS "gea: Catch2 2 not found (Debian package catch2), the unit tests are left out")
endif()

option(GEA_TEST_SKIP_LARGE "Skip the tests tagged [large] (full GEA-size models)" OFF)
option(GEA_TEST_HEADERS_ALONE "Build test_headers_alone (every public header compiled on its own)" ON)

set(GEA_TEST_DATA_DIR "${CMAKE_CURRENT_SOURCE_DIR}/data")
# Real datasets written by others, kept outside the repository; the tests that
# read them skip when the folder is absent.
set(GEA_SHARED_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH
    "Folder of third-party datasets the data-format tests read when present")

set(gea_test_entries "")
if(Catch2_FOUND)
  add_library(gea_catch_main OBJECT catch_main.cpp)
  target_link_libraries(gea_catch_main PUBLIC Catch2::Catch2)
  file(GLOB gea_test_entries LIST_DIRECTORIES true CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*")
endif()
foreach(entry IN LISTS gea_test_entries)
  get_filename_component(component "${entry}" NAME)
  if(NOT IS_DIRECTORY "${entry}" OR component STREQUAL "data" OR component STREQUAL "consumer" OR component STREQUAL "tree")
    continue()
  endif()
  file(GLOB sources CONFIGURE_DEPENDS "${entry}/*.cpp")
  if(NOT sources)
    continue()
  endif()
  # The folders that test an optional target are left out without it (the
  # configure output says which, and why); gea's CI requires every one.
  set(needs "")
  if(component STREQUAL "vision")
    set(needs gea::vision)
  elseif(component STREQUAL "data_formats")
    set(needs gea::tfrecord gea::vision)
  endif()
  set(missing "")
  foreach(t IN LISTS needs)
    if(NOT TARGET ${t})
      list(APPEND missing ${t})
    endif()
  endforeach()
  if(missing)
    list(JOIN missing " and " missing)
    message(STATUS "gea: tests/${component} needs ${missing}, left out")
    continue()
  endif()
  set(target test_${component})
  add_executable(${target} ${sources} $<TARGET_OBJECTS:gea_catch_main>)
  target_link_libraries(${target} PRIVATE gea::gea Catch2::Catch2 ${needs})
  target_include_directories(${target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/support)
  # ---- tests/data_formats: the optional data-format targets ----
  if(component STREQUAL "data_formats")
    if(TARGET gea::hdf5)
      target_link_libraries(${target} PRIVATE gea::hdf5)
      target_compile_definitions(${target} PRIVATE GEA_TEST_HAVE_HDF5=1)
    else()
      message(STATUS "tests/data_formats: HDF5 (libhdf5-dev) not found, the HDF5 tests are left out")
    endif()
  endif()
  # ---- end of tests/data_formats ----
  target_compile_definitions(${target} PRIVATE GEA_TEST_DATA_DIR="${GEA_TEST_DATA_DIR}"
                                               GEA_SHARED_DATA_DIR="${GEA_SHARED_DATA_DIR}")
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic)
  set(filter "")
  if(GEA_TEST_SKIP_LARGE)
    set(filter "~[large]")
  endif()
  add_test(NAME ${component} COMMAND ${target} ${filter})
endforeach()

# Every public header compiles alone: one generated translation unit each, for
# the top level and every subfolder but detail/. A header that includes an
# optional library (directly or through a gea header) is compiled when its
# target exists, and linked with it.
set(gea_include_dir "${PROJECT_SOURCE_DIR}/include")
file(GLOB gea_public_headers RELATIVE "${gea_include_dir}" CONFIGURE_DEPENDS
     "${gea_include_dir}/gea/*.hpp" "${gea_include_dir}/gea/*/*.hpp")
# The headers that need an optional library, and the target that brings it.
set(gea_optional_headers
  gea/vision/preprocess.hpp=gea::vision
  gea/data/hdf5.hpp=gea::hdf5
  gea/data/tfrecord.hpp=gea::tfrecord
  gea/data/openx.hpp=gea::tfrecord
  gea/data/android_control.hpp=gea::tfrecord
  gea/data/android_control_images.hpp=gea::tfrecord,gea::vision
  gea/data/episode_images.hpp=gea::vision
  gea/data/sft_images.hpp=gea::vision
  gea/distributed/mpi.hpp=gea::mpi)
set(header_sources "")
set(header_targets "")
if(NOT GEA_TEST_HEADERS_ALONE)
  # (tools/check.sh's sanitizer build: the check compiles and runs no code, and
  # the Release build has made it already.)
  set(gea_public_headers_alone "")
else()
  set(gea_public_headers_alone ${gea_public_headers})
endif()
foreach(header IN LISTS gea_public_headers_alone)
  if(header MATCHES "^gea/detail/")
    continue()
  endif()
  set(needs "")
  foreach(entry IN LISTS gea_optional_headers)
    if(entry MATCHES "^${header}=(.*)$")
      string(REPLACE "," ";" needs "${CMAKE_MATCH_1}")
    endif()
  endforeach()
  set(have TRUE)
  foreach(t IN LISTS needs)
    if(NOT TARGET ${t})
      set(have FALSE)
    endif()
  endforeach()
  if(NOT have)
    continue()
  endif()
  list(APPEND header_targets ${needs})
  string(REGEX REPLACE "^gea/(.*)\\.hpp$" "\\1" stem "${header}")
  string(REPLACE "/" "__" stem "${stem}")
  set(tu "${CMAKE_CURRENT_BINARY_DIR}/headers/${stem}.cpp")
  file(CONFIGURE OUTPUT "${tu}" CONTENT "#include <${header}>\n#include <${header}>\n")
  list(APPEND header_sources "${tu}")
endforeach()
if(GEA_TEST_HEADERS_ALONE)
  list(REMOVE_DUPLICATES header_targets)
  file(CONFIGURE OUTPUT "${CMAKE_CURRENT_BINARY_DIR}/headers/main.cpp" CONTENT "int main() { return 0; }\n")
  add_executable(test_headers_alone ${header_sources} "${CMAKE_CURRENT_BINARY_DIR}/headers/main.cpp")
  target_link_libraries(test_headers_alone PRIVATE gea::gea ${header_targets})
  target_compile_options(test_headers_alone PRIVATE -Wall -Wextra -Wpedantic)
  add_test(NAME headers_alone COMMAND test_headers_alone)
endif()

# The fuzz targets replay their seed corpora (tests/fuzz/replay.cmake).
include(fuzz/replay.cmake)

# The tree follows its layout rules (tests/tree/check_tree.cmake): umbrellas,
# gea.hpp, the folders' dependencies, the committed version header.
add_test(NAME tree_layout COMMAND ${CMAKE_COMMAND} -DGEA_INCLUDE_DIR=${gea_include_dir}
         -DGEA_VERSION=${PROJECT_VERSION} -P ${CMAKE_CURRENT_SOURCE_DIR}/tree/check_tree.cmake)

# Multi-process tests under mpirun (tests/mpi/src/, outside the glob above).
if(TARGET gea::mpi AND Catch2_FOUND)
  add_subdirectory(mpi)
endif()
