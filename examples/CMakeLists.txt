# Each folder examples/<name>/ is one copyable program whose CMakeLists.txt also
# builds on its own against an installed gea (find_package(gea)). Here, inside
# gea's build, each one calls gea_example_setup() to get gea's native flags and
# a CTest entry that runs it on a small default.

# gea_example_setup(<target> [ARGS <arguments for the test run>...]
#                   [BAD_ARGS <a malformed command line>...]
#                   [MPI_ARGS <arguments for a run under mpirun -np 2>...]
#                   [SMALL_ARGS <...>] [MPI_SMALL_ARGS <...>])
# SMALL_ARGS / MPI_SMALL_ARGS replace ARGS / MPI_ARGS when GEA_TEST_SKIP_LARGE is
# ON (the sanitizer build of tools/check.sh, where code runs 10-30x slower):
# the same code paths on less work, without the checks that need the full run.
# Besides the run, every example is checked to print its usage on --help
# (exit 0) and to reject an unknown flag, and BAD_ARGS, with exit status 2.
# With MPI_ARGS and gea::mpi, the example is built data-parallel
# (GEA_EXAMPLE_MPI, examples/common/launch.hpp) and also run with 2 processes.
set(GEA_EXPECT_EXIT "${CMAKE_CURRENT_LIST_DIR}/common/expect_exit.cmake")
function(gea_example_setup target)
  cmake_parse_arguments(EX "" "" "ARGS;BAD_ARGS;MPI_ARGS;SMALL_ARGS;MPI_SMALL_ARGS" ${ARGN})
  if(GEA_TEST_SKIP_LARGE AND EX_SMALL_ARGS)
    set(EX_ARGS ${EX_SMALL_ARGS})
  endif()
  if(GEA_TEST_SKIP_LARGE AND EX_MPI_SMALL_ARGS)
    set(EX_MPI_ARGS ${EX_MPI_SMALL_ARGS})
  endif()
  if(GEA_NATIVE)
    target_compile_options(${target} PRIVATE -march=native)
  endif()
  if(GEA_BUILD_TESTS)
    add_test(NAME example_${target} COMMAND ${target} ${EX_ARGS}
             WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
    add_test(NAME example_${target}_cli
             COMMAND ${CMAKE_COMMAND} "-DCOMMAND=$<TARGET_FILE:${target}>;--help" -DEXIT=0
                     "-DOUTPUT_MATCH=usage: ${target}.*--help" -P ${GEA_EXPECT_EXIT})
    add_test(NAME example_${target}_unknown_flag
             COMMAND ${CMAKE_COMMAND} "-DCOMMAND=$<TARGET_FILE:${target}>;--no-such-flag" -DEXIT=2
                     "-DOUTPUT_MATCH=unknown option --no-such-flag" -P ${GEA_EXPECT_EXIT})
    if(EX_MPI_ARGS AND TARGET gea::mpi)
      set_tests_properties(example_${target} PROPERTIES ENVIRONMENT "${GEA_MPI_SINGLETON_ENV}")
      add_test(NAME example_${target}_mpi
               COMMAND ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} 2 ${MPIEXEC_PREFLAGS} $<TARGET_FILE:${target}>
                       ${EX_MPI_ARGS} ${MPIEXEC_POSTFLAGS}
               WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
      # RUN_SERIAL: tools/check.sh runs ctest -j; a run under mpirun (2 ranks,
      # each with its threads) runs alone.
      set_tests_properties(example_${target}_mpi PROPERTIES ENVIRONMENT "${GEA_MPIRUN_ENV}" TIMEOUT 900 RUN_SERIAL ON)
    endif()
    if(EX_BAD_ARGS)
      add_test(NAME example_${target}_bad_args
               COMMAND ${CMAKE_COMMAND} "-DCOMMAND=$<TARGET_FILE:${target}>;${EX_BAD_ARGS}" -DEXIT=2
                       -P ${GEA_EXPECT_EXIT})
    endif()
  endif()
endfunction()

file(GLOB gea_example_dirs LIST_DIRECTORIES true CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*")
foreach(dir IN LISTS gea_example_dirs)
  if(IS_DIRECTORY "${dir}" AND EXISTS "${dir}/CMakeLists.txt")
    add_subdirectory("${dir}")
  endif()
endforeach()
