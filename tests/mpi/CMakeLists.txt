# Tests that run as several processes under mpirun (MPIEXEC_EXECUTABLE from
# FindMPI), with GEA_MPIRUN_ENV (top-level CMakeLists.txt). Their sources live
# in src/, where tests/CMakeLists.txt's glob of component folders does not
# take them.
set(GEA_MPI_RANKS 2)
set(gea_mpi_env ${GEA_MPIRUN_ENV})
set(gea_mpirun ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} ${GEA_MPI_RANKS} ${MPIEXEC_PREFLAGS})

function(gea_mpi_program name)
  add_executable(mpi_${name} src/${name}.cpp)
  target_link_libraries(mpi_${name} PRIVATE gea::mpi Catch2::Catch2)
  target_include_directories(mpi_${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../support)
  target_compile_definitions(mpi_${name} PRIVATE GEA_TEST_DATA_DIR="${GEA_TEST_DATA_DIR}")
  target_compile_options(mpi_${name} PRIVATE -Wall -Wextra -Wpedantic)
endfunction()

# Collectives, call checks and the replica check: a Catch2 session on every rank.
gea_mpi_program(communicator)
add_test(NAME mpi_communicator COMMAND ${gea_mpirun} $<TARGET_FILE:mpi_communicator> ${MPIEXEC_POSTFLAGS})
set_tests_properties(mpi_communicator PROPERTIES ENVIRONMENT "${gea_mpi_env}" TIMEOUT 120)

# 2 ranks at per-rank batch b against 1 process at 2b on the same data.
gea_mpi_program(equivalence_tokenizer)
add_test(NAME mpi_equivalence_tokenizer COMMAND ${gea_mpirun} $<TARGET_FILE:mpi_equivalence_tokenizer> "~[mismatch]" ${MPIEXEC_POSTFLAGS})
set_tests_properties(mpi_equivalence_tokenizer PROPERTIES ENVIRONMENT "${gea_mpi_env}" TIMEOUT 300)
# Ranks whose configs or normalisers differ are refused, within 30 s.
add_test(NAME mpi_tokenizer_mismatch COMMAND ${gea_mpirun} $<TARGET_FILE:mpi_equivalence_tokenizer> "[mismatch]" ${MPIEXEC_POSTFLAGS})
set_tests_properties(mpi_tokenizer_mismatch PROPERTIES ENVIRONMENT "${gea_mpi_env}" TIMEOUT 30)
gea_mpi_program(equivalence_ppo)
add_test(NAME mpi_equivalence_ppo COMMAND ${gea_mpirun} $<TARGET_FILE:mpi_equivalence_ppo> ${MPIEXEC_POSTFLAGS})
set_tests_properties(mpi_equivalence_ppo PROPERTIES ENVIRONMENT "${gea_mpi_env}" TIMEOUT 300)

# GEA's SFT shards: 2 ranks, each its block of episodes, against 1 process
# (synthetic episodes, and the real bridge folder when it is beside the tree).
if(TARGET gea::tfrecord AND TARGET gea::vision)
  gea_mpi_program(sft_shards)
  target_link_libraries(mpi_sft_shards PRIVATE gea::tfrecord gea::vision)
  target_compile_definitions(mpi_sft_shards PRIVATE GEA_SHARED_DATA_DIR="${GEA_SHARED_DATA_DIR}")
  add_test(NAME mpi_sft_shards COMMAND ${gea_mpirun} $<TARGET_FILE:mpi_sft_shards> ${MPIEXEC_POSTFLAGS})
  set_tests_properties(mpi_sft_shards PROPERTIES ENVIRONMENT "${gea_mpi_env}" TIMEOUT 120)
endif()

# NaN on one rank in the RL collectives: every rank leaves with an error, none
# hangs (a Catch2 session on every rank that checks both ranks' errors).
gea_mpi_program(rl_failure)
add_test(NAME mpi_rl_failure COMMAND ${gea_mpirun} $<TARGET_FILE:mpi_rl_failure> ${MPIEXEC_POSTFLAGS})
set_tests_properties(mpi_rl_failure PROPERTIES ENVIRONMENT "${gea_mpi_env}" TIMEOUT 30)

# MPI's thread level and gea's threads per rank: under taskset -c 0 every
# rank may use one CPU, so gea's pool must default to one thread.
gea_mpi_program(threads)
add_test(NAME mpi_threads COMMAND ${gea_mpirun} $<TARGET_FILE:mpi_threads> ${MPIEXEC_POSTFLAGS})
add_test(NAME mpi_threads_single COMMAND ${gea_mpirun} $<TARGET_FILE:mpi_threads> single ${MPIEXEC_POSTFLAGS})
set_tests_properties(mpi_threads mpi_threads_single PROPERTIES ENVIRONMENT "${gea_mpi_env}" TIMEOUT 60)
find_program(GEA_TASKSET taskset)
if(GEA_TASKSET)
  add_test(NAME mpi_threads_one_cpu
           COMMAND ${GEA_TASKSET} -c 0 ${gea_mpirun} --bind-to none $<TARGET_FILE:mpi_threads> ${MPIEXEC_POSTFLAGS})
  set_tests_properties(mpi_threads_one_cpu PROPERTIES ENVIRONMENT "${gea_mpi_env};GEA_TEST_EXPECT_THREADS=1" TIMEOUT 60)
endif()

# A rank that fails makes the whole job stop with an error, well within
# WITHIN seconds (the CTest timeout is the backstop against a hang).
gea_mpi_program(failure)
set(GEA_EXPECT_FAILURE ${CMAKE_CURRENT_SOURCE_DIR}/expect_failure.cmake)
function(gea_mpi_failure mode match)
  add_test(NAME mpi_failure_${mode}
           COMMAND ${CMAKE_COMMAND} "-DCOMMAND=${gea_mpirun};$<TARGET_FILE:mpi_failure>;${mode};${MPIEXEC_POSTFLAGS}"
                   "-DOUTPUT_MATCH=${match}" -DWITHIN=30 -P ${GEA_EXPECT_FAILURE})
  set_tests_properties(mpi_failure_${mode} PROPERTIES ENVIRONMENT "${gea_mpi_env}" TIMEOUT 90)
endfunction()
gea_mpi_failure(throw "rank 1 of 2 aborts the job: an exception left the MpiCommunicator's scope")
gea_mpi_failure(caught "rank 1 of 2 aborts the job: gea::test_failure.*rank 1 fails on purpose")
gea_mpi_failure(kill "signal 9")
gea_mpi_failure(stuck "no answer from the other ranks within 2 s")
gea_mpi_failure(left "aborts the job: .*rank 0 reduces 'failure.step' .all_reduce_sum.float., 1000 elements., rank 1 left .destroyed its MpiCommunicator.")
gea_mpi_failure(left_while_computing "rank 1 of 2 aborts the job: .*the other ranks did not reach their MpiCommunicator's end within 2 s")
gea_mpi_failure(left_unchecked "rank 1 of 2 aborts the job: .*the other ranks did not reach their MpiCommunicator's end within 2 s")
gea_mpi_failure(count "rank 0 reduces 'failure.wrong_count' .all_reduce_sum.float., 3 elements., rank 1 reduces 'failure.wrong_count' .all_reduce_sum.float., 4 elements.")
gea_mpi_failure(order "rank 0 broadcasts 'failure.order' from rank 0 .broadcast.float., 1000 elements., rank 1 reduces 'failure.order'")
gea_mpi_failure(tags "rank 0 reduces 'policy.gradients' .all_reduce_sum.float., 64 elements., rank 1 reduces 'value.gradients' .all_reduce_sum.float., 64 elements.")
# tools/check.sh runs ctest -j: each run under mpirun runs alone, so that its
# timeouts (a stuck rank must be named within seconds) measure it, not its neighbours.
get_property(mpi_tests DIRECTORY PROPERTY TESTS)
if(mpi_tests)
  set_tests_properties(${mpi_tests} PROPERTIES RUN_SERIAL ON)
endif()
