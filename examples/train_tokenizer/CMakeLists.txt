cmake_minimum_required(VERSION 3.21)
project(train_tokenizer CXX)
if(NOT TARGET gea::gea)
  find_package(gea CONFIG REQUIRED)
endif()
add_executable(train_tokenizer main.cpp)
target_link_libraries(train_tokenizer PRIVATE gea::gea)
# --hdf5 and --tfrecord when gea has the optional data-format targets.
if(TARGET gea::hdf5)
  target_link_libraries(train_tokenizer PRIVATE gea::hdf5)
  target_compile_definitions(train_tokenizer PRIVATE GEA_EXAMPLE_WITH_HDF5)
endif()
if(TARGET gea::tfrecord)
  target_link_libraries(train_tokenizer PRIVATE gea::tfrecord)
  target_compile_definitions(train_tokenizer PRIVATE GEA_EXAMPLE_WITH_TFRECORD)
endif()
target_include_directories(train_tokenizer PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../common)  # args.hpp, progress.hpp
if(TARGET gea::mpi)  # data-parallel under mpirun (examples/common/launch.hpp)
  target_link_libraries(train_tokenizer PRIVATE gea::mpi)
  target_compile_definitions(train_tokenizer PRIVATE GEA_EXAMPLE_MPI)
endif()
if(COMMAND gea_example_setup)
  gea_example_setup(train_tokenizer BAD_ARGS --seed -3 ARGS --steps 700 --require-usage 0.5 --out ci_tokenizer.safetensors
                   MPI_ARGS --steps 300 --batch 128 --out ci_tokenizer_mpi.safetensors
                   SMALL_ARGS --steps 100 --out ci_tokenizer.safetensors
                   MPI_SMALL_ARGS --steps 40 --batch 128 --out ci_tokenizer_mpi.safetensors)
endif()
# Every reader on the generated files of tests/data (tools/golden/datasets.py).
set(train_tokenizer_data ${CMAKE_CURRENT_SOURCE_DIR}/../../tests/data)
if(COMMAND gea_example_setup AND GEA_BUILD_TESTS AND TARGET gea::hdf5 AND TARGET gea::tfrecord
   AND EXISTS ${train_tokenizer_data}/robomimic_lift.hdf5)
  add_test(NAME example_train_tokenizer_datasets
           COMMAND train_tokenizer --steps 60 --batch 64 --hidden 64 --latent 16 --codes 16
                   --hdf5 robomimic_lift=${train_tokenizer_data}/robomimic_lift.hdf5
                   --hdf5 libero=${train_tokenizer_data}/libero_demo.hdf5
                   --hdf5 maniskill=${train_tokenizer_data}/maniskill_traj.h5
                   --hdf5 custom=${train_tokenizer_data}/hdf5_custom.h5:episodes/*/act
                   --hdf5 aloha=${train_tokenizer_data}/aloha_sim
                   --tfrecord openx=${train_tokenizer_data}/openx_toy
                   --tfrecord fractal=${train_tokenizer_data}/openx_dict --rlds-actions fractal=fractal20220817_data
                   --stats-in ${train_tokenizer_data}/openvla_dataset_statistics.json
                   --stats-out ci_dataset_statistics.json --out ci_datasets_tokenizer.safetensors
           WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
  # A statistics entry that names no embodiment is an error naming both lists, not a silent skip.
  add_test(NAME example_train_tokenizer_stats_unmatched
           COMMAND ${CMAKE_COMMAND}
                   "-DCOMMAND=$<TARGET_FILE:train_tokenizer>;--steps;1;--stats-in;${train_tokenizer_data}/norm_stats/lerobot_v2.1"
                   -DEXIT=1 "-DOUTPUT_MATCH=matches no embodiment" -P ${GEA_EXPECT_EXIT})
  if(TARGET gea::mpi)
    set_tests_properties(example_train_tokenizer_datasets example_train_tokenizer_stats_unmatched
                         PROPERTIES ENVIRONMENT "${GEA_MPI_SINGLETON_ENV}")
  endif()
endif()
