cmake_minimum_required(VERSION 3.21)
project(format_prompt CXX)
if(NOT TARGET gea::gea)
  find_package(gea CONFIG REQUIRED)
endif()
add_executable(format_prompt main.cpp)
target_link_libraries(format_prompt PRIVATE gea::gea)
target_include_directories(format_prompt PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../common)  # args.hpp, progress.hpp
if(COMMAND gea_example_setup)
  # Inside gea's build: read gea's own data/domains.json (run without
  # --domains, the example uses the table compiled into the header).
  gea_example_setup(format_prompt BAD_ARGS --context 0 calvin pick ARGS --domains ${gea_SOURCE_DIR}/data/domains.json
                    android_control "turn on airplane mode")
endif()
