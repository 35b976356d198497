# libFuzzer targets for gea's readers of outside input. Built on their own with
# clang (libFuzzer is clang's):
#   cmake -S tests/fuzz -B build/fuzz -DCMAKE_CXX_COMPILER=clang++-14 && cmake --build build/fuzz
# tests/fuzz/run does that and runs every target for a bounded time.
cmake_minimum_required(VERSION 3.21)
project(gea_fuzz CXX)
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "tests/fuzz needs clang for libFuzzer (-DCMAKE_CXX_COMPILER=clang++-14)")
endif()
add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../.. gea)
set(flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g -O1)
file(GLOB targets CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/targets/fuzz_*.cpp)
foreach(source IN LISTS targets)
  get_filename_component(name ${source} NAME_WE)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE gea::gea)
  target_compile_options(${name} PRIVATE ${flags})
  target_link_options(${name} PRIVATE ${flags})
endforeach()
