# The fuzz targets as plain executables that replay their seed corpus
# (tests/fuzz/corpus/<name>/) under ctest, built by the project's compiler
# with its flags: no libFuzzer, no clang needed. tests/fuzz/run fuzzes them.
file(GLOB gea_fuzz_targets CONFIGURE_DEPENDS "${CMAKE_CURRENT_LIST_DIR}/targets/fuzz_*.cpp")
foreach(source IN LISTS gea_fuzz_targets)
  get_filename_component(target "${source}" NAME_WE)
  string(REGEX REPLACE "^fuzz_" "" name "${target}")
  set(corpus "${CMAKE_CURRENT_LIST_DIR}/corpus/${name}")
  if(NOT IS_DIRECTORY "${corpus}")
    message(FATAL_ERROR "tests/fuzz: ${target} has no seed corpus at tests/fuzz/corpus/${name}/")
  endif()
  add_executable(replay_${target} "${source}" "${CMAKE_CURRENT_LIST_DIR}/replay/main.cpp")
  target_link_libraries(replay_${target} PRIVATE gea::gea)
  target_compile_options(replay_${target} PRIVATE -Wall -Wextra -Wpedantic)
  add_test(NAME ${target} COMMAND replay_${target} "${corpus}")
endforeach()
