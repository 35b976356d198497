# Each folder examples/<name>/ is one copyable program whose CMakeLists.txt also
# builds on its own against an installed gea (find_package(gea)). Here, inside
# gea's build, each one calls gea_example_setup() to get gea's native flags and
# a CTest entry that runs it on a small default.

# gea_example_setup(<target> [ARGS <arguments for the test run>...])
function(gea_example_setup target)
  cmake_parse_arguments(EX "" "" "ARGS" ${ARGN})
  if(GEA_NATIVE)
    target_compile_options(${target} PRIVATE -march=native)
  endif()
  if(GEA_BUILD_TESTS)
    add_test(NAME example_${target} COMMAND ${target} ${EX_ARGS}
             WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
  endif()
endfunction()

file(GLOB gea_example_dirs LIST_DIRECTORIES true CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*")
foreach(dir IN LISTS gea_example_dirs)
  if(IS_DIRECTORY "${dir}" AND EXISTS "${dir}/CMakeLists.txt")
    add_subdirectory("${dir}")
  endif()
endforeach()
