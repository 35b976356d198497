cmake_minimum_required(VERSION 3.21)
project(make_sft_data CXX)
if(NOT TARGET gea::gea)
  find_package(gea CONFIG REQUIRED COMPONENTS tfrecord vision hdf5)
endif()
# RLDS reading (gea::tfrecord), HDF5 reading (gea::hdf5) and image resizing
# (gea::vision, OpenCV) are all needed.
if(TARGET gea::tfrecord AND TARGET gea::vision AND TARGET gea::hdf5)
  add_executable(make_sft_data main.cpp)
  target_link_libraries(make_sft_data PRIVATE gea::gea gea::tfrecord gea::vision gea::hdf5)
  target_include_directories(make_sft_data PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../common)  # args.hpp, launch.hpp
  if(TARGET gea::mpi)  # each process its block of episodes under mpirun (examples/common/launch.hpp)
    target_link_libraries(make_sft_data PRIVATE gea::mpi)
    target_compile_definitions(make_sft_data PRIVATE GEA_EXAMPLE_MPI)
  endif()
  if(COMMAND gea_example_setup)
    # The CI runs: a small RLDS folder with images written in TFDS's layout
    # (tests/data/rlds_splits, tools/golden/rlds.py: 4-d actions, so the
    # meta_world domain's prompt), always; and the real bridge folder beside the
    # tree (../shared/data, tests' GEA_SHARED_DATA_DIR) at a small tower size,
    # skipped (77) when it is absent.
    set(make_sft_data_toy "${CMAKE_CURRENT_SOURCE_DIR}/../../tests/data/rlds_splits")
    if(DEFINED GEA_SHARED_DATA_DIR)
      set(make_sft_data_bridge "${GEA_SHARED_DATA_DIR}/octo_bridge")
    else()
      set(make_sft_data_bridge "${CMAKE_CURRENT_SOURCE_DIR}/../../../shared/data/octo_bridge")
    endif()
    set(make_sft_data_small --image-size 32 --tokens-per-image 16 --tokenizer-steps 100 --samples-per-shard 4)
    gea_example_setup(make_sft_data
                      ARGS ${make_sft_data_toy} ci_sft_toy --image observation/image --domain meta_world ${make_sft_data_small}
                      BAD_ARGS ${make_sft_data_toy} ci_sft_bad --context 0
                      MPI_ARGS ${make_sft_data_toy} ci_sft_toy_mpi --image observation/image --domain meta_world
                               ${make_sft_data_small})
    if(GEA_BUILD_TESTS)
      set_tests_properties(example_make_sft_data PROPERTIES FIXTURES_SETUP make_sft_data_toy)
      add_test(NAME example_make_sft_data_bridge
               COMMAND make_sft_data ${make_sft_data_bridge} ci_sft --image-size 64 --tokens-per-image 16
                       --tokenizer-steps 100 --samples-per-shard 64 --skip-missing
               WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
      set_tests_properties(example_make_sft_data_bridge PROPERTIES SKIP_RETURN_CODE 77 FIXTURES_SETUP make_sft_data_bridge)
      if(TARGET gea::mpi)
        set_tests_properties(example_make_sft_data_bridge PROPERTIES ENVIRONMENT "${GEA_MPI_SINGLETON_ENV}")
      endif()
      # HDF5 sources (tests/data, tools/golden/hdf5_layouts.py): robomimic's
      # demos (no instruction in the file: --instruction; 7-d, so calvin's
      # prompt), LIBERO's (its instruction from problem_info), ALOHA's folder of
      # episode files (14-d: a domain of aloha_domain.json), the errors
      # without an instruction or with an image stream the file lacks, and a
      # 2-rank run whose samples are the 1-process run's, byte for byte.
      set(make_sft_data_data "${CMAKE_CURRENT_SOURCE_DIR}/../../tests/data")
      set(make_sft_data_robomimic --hdf5 ${make_sft_data_data}/robomimic_images.hdf5)
      set(make_sft_data_hdf5_small --context 2 --image-size 32 --tokens-per-image 16 --tokenizer-steps 100
                                   --samples-per-shard 3)
      add_test(NAME example_make_sft_data_robomimic
               COMMAND make_sft_data ${make_sft_data_robomimic} ci_sft_robomimic --instruction "lift the cube"
                       --domain calvin ${make_sft_data_hdf5_small}
               WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
      set_tests_properties(example_make_sft_data_robomimic PROPERTIES FIXTURES_SETUP make_sft_data_robomimic)
      add_test(NAME example_make_sft_data_libero
               COMMAND make_sft_data --hdf5 ${make_sft_data_data}/libero_language.hdf5 ci_sft_libero --image agentview_rgb
                       --domain calvin ${make_sft_data_hdf5_small}
               WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
      add_test(NAME example_make_sft_data_aloha
               COMMAND make_sft_data --hdf5 ${make_sft_data_data}/aloha_sim ci_sft_aloha --image images/top
                       --domains ${CMAKE_CURRENT_SOURCE_DIR}/aloha_domain.json --instruction "transfer the cube"
                       --domain aloha ${make_sft_data_hdf5_small}
               WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
      add_test(NAME example_make_sft_data_hdf5_no_instruction
               COMMAND ${CMAKE_COMMAND}
                       "-DCOMMAND=$<TARGET_FILE:make_sft_data>;${make_sft_data_robomimic};ci_sft_bad;--domain;calvin"
                       -DEXIT=1 "-DOUTPUT_MATCH=robomimic_images.hdf5: no instruction.*problem_info.*--instruction TEXT"
                       -P ${GEA_EXPECT_EXIT}
               WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
      add_test(NAME example_make_sft_data_hdf5_no_image
               COMMAND ${CMAKE_COMMAND}
                       "-DCOMMAND=$<TARGET_FILE:make_sft_data>;${make_sft_data_robomimic};ci_sft_bad;--domain;calvin;--instruction;x;--image;wrist_image"
                       -DEXIT=1 "-DOUTPUT_MATCH=wrist_image" -P ${GEA_EXPECT_EXIT}
               WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
      if(TARGET gea::mpi)
        set_tests_properties(example_make_sft_data_robomimic example_make_sft_data_libero example_make_sft_data_aloha
                             example_make_sft_data_hdf5_no_instruction example_make_sft_data_hdf5_no_image
                             PROPERTIES ENVIRONMENT "${GEA_MPI_SINGLETON_ENV}")
        add_test(NAME example_make_sft_data_robomimic_mpi
                 COMMAND ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} 2 ${MPIEXEC_PREFLAGS} $<TARGET_FILE:make_sft_data>
                         ${make_sft_data_robomimic} ci_sft_robomimic_mpi --instruction "lift the cube"
                         --tokenizer ci_sft_robomimic/tokenizer.safetensors --domain calvin ${make_sft_data_hdf5_small} ${MPIEXEC_POSTFLAGS}
                 WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
        set_tests_properties(example_make_sft_data_robomimic_mpi PROPERTIES ENVIRONMENT "${GEA_MPIRUN_ENV}" TIMEOUT 300 RUN_SERIAL ON
                             FIXTURES_REQUIRED make_sft_data_robomimic FIXTURES_SETUP make_sft_data_robomimic_mpi)
        add_test(NAME example_make_sft_data_robomimic_mpi_same
                 COMMAND ${CMAKE_COMMAND} -DA=ci_sft_robomimic -DB=ci_sft_robomimic_mpi -DWORK=ci_sft_robomimic_compare
                         -P ${CMAKE_CURRENT_SOURCE_DIR}/compare_runs.cmake
                 WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
        set_tests_properties(example_make_sft_data_robomimic_mpi_same PROPERTIES
                             FIXTURES_REQUIRED "make_sft_data_robomimic;make_sft_data_robomimic_mpi")
      endif()
      # The PyTorch Dataset of tools/torch on the shards those runs wrote, where
      # /usr/bin/python3 has torch and numpy (and cv2 and protobuf, for the
      # checks against the source records).
      find_program(GEA_SYSTEM_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
      if(GEA_SYSTEM_PYTHON)
        execute_process(COMMAND ${GEA_SYSTEM_PYTHON} -c "import torch, numpy, cv2, google.protobuf"
                        RESULT_VARIABLE make_sft_data_no_torch OUTPUT_QUIET ERROR_QUIET)
        if(make_sft_data_no_torch EQUAL 0)
          set(make_sft_data_pytest ${CMAKE_CURRENT_SOURCE_DIR}/../../tools/torch/test_gea_sft_dataset.py)
          add_test(NAME make_sft_data_torch_dataset_toy
                   COMMAND ${GEA_SYSTEM_PYTHON} ${make_sft_data_pytest} ${CMAKE_CURRENT_BINARY_DIR}/ci_sft_toy ${make_sft_data_toy})
          set_tests_properties(make_sft_data_torch_dataset_toy PROPERTIES FIXTURES_REQUIRED make_sft_data_toy TIMEOUT 300)
          add_test(NAME make_sft_data_torch_dataset
                   COMMAND ${GEA_SYSTEM_PYTHON} ${make_sft_data_pytest} ${CMAKE_CURRENT_BINARY_DIR}/ci_sft ${make_sft_data_bridge})
          set_tests_properties(make_sft_data_torch_dataset PROPERTIES SKIP_RETURN_CODE 77
                               FIXTURES_REQUIRED make_sft_data_bridge TIMEOUT 300)
        else()
          message(STATUS "make_sft_data: ${GEA_SYSTEM_PYTHON} lacks torch / numpy / cv2 / protobuf, the PyTorch Dataset tests are left out")
        endif()
      endif()
    endif()
  endif()
endif()
