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
add_test(NAME mpi_equivalence_tokenizer COMMAND ${gea_mpirun} $<TARGET_FILE:mpi_equivalence_tokenizer> ${MPIEXEC_POSTFLAGS})
set_tests_properties(mpi_equivalence_tokenizer PROPERTIES ENVIRONMENT "${gea_mpi_env}" TIMEOUT 300)
gea_mpi_program(equivalence_ppo)
add_test(NAME mpi_equivalence_ppo COMMAND ${gea_mpirun} $<TARGET_FILE:mpi_equivalence_ppo> ${MPIEXEC_POSTFLAGS})
set_tests_properties(mpi_equivalence_ppo PROPERTIES ENVIRONMENT "${gea_mpi_env}" TIMEOUT 300)

# NaN on one rank in the RL collectives: every rank leaves with an error, none
# hangs (a Catch2 session on every rank that checks both ranks' errors).
gea_mpi_program(rl_failure)
add_test(NAME mpi_rl_failure COMMAND ${gea_mpirun} $<TARGET_FILE:mpi_rl_failure> ${MPIEXEC_POSTFLAGS})
set_tests_properties(mpi_rl_failure PROPERTIES ENVIRONMENT "${gea_mpi_env}" TIMEOUT 30)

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
gea_mpi_failure(count "this rank passes [0-9]+ elements, the ranks pass 3 to 4")
gea_mpi_failure(order "the ranks make different calls: this is call #[0-9]+ here")
