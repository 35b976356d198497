cmake_minimum_required(VERSION 3.21)
project(android_control CXX)
if(NOT TARGET gea::gea)
  find_package(gea CONFIG REQUIRED)
endif()
if(NOT TARGET gea::vision)
  message(STATUS "android_control: gea::vision (OpenCV) not available, example skipped")
  return()
endif()
add_executable(android_control main.cpp)
target_link_libraries(android_control PRIVATE gea::gea gea::vision)
target_include_directories(android_control PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../common)  # args.hpp, progress.hpp
if(COMMAND gea_example_setup)
  gea_example_setup(android_control BAD_ARGS --tolerance -1 x.json ARGS
    ${CMAKE_CURRENT_SOURCE_DIR}/data/episode.json
    --predictions ${CMAKE_CURRENT_SOURCE_DIR}/data/predictions.txt
    --render android_control_grid.png
    --expect-correct 7)
endif()
