cmake_minimum_required(VERSION 3.21)
project(detokenize CXX)
if(NOT TARGET gea::gea)
  find_package(gea CONFIG REQUIRED)
endif()
add_executable(detokenize main.cpp)
target_link_libraries(detokenize PRIVATE gea::gea)
target_include_directories(detokenize PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../common)  # args.hpp, progress.hpp
if(COMMAND gea_example_setup)
  gea_example_setup(detokenize ARGS ${CMAKE_CURRENT_SOURCE_DIR}/../../tests/data/tokenizer_torch_checkpoint.safetensors
                    arm7 30001 30005 30002 30003)
endif()
