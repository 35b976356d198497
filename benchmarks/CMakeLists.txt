# One Google Benchmark binary, gea_bench, from every benchmarks/*.cpp, built
# when Google Benchmark is found. The peers (libtorch from libtorch-dev, FAISS
# from libfaiss-dev, oneDNN from libdnnl-dev) are measured in the same binary
# on the same data when found; GEA_BENCH_HAVE_TORCH / GEA_BENCH_HAVE_FAISS /
# GEA_BENCH_HAVE_ONEDNN tell the sources which are present.

# gea_bench_mpi: data-parallel costs under mpirun (every rank runs the same
# fixed repetitions, so it is a plain program rather than Google Benchmark).
if(TARGET gea::mpi)
  add_executable(gea_bench_mpi mpi/data_parallel.cpp)
  target_link_libraries(gea_bench_mpi PRIVATE gea::mpi)
  if(GEA_NATIVE)
    target_compile_options(gea_bench_mpi PRIVATE -march=native)
  endif()
endif()

find_package(benchmark QUIET)
if(NOT benchmark_FOUND)
  message(STATUS "gea_bench: Google Benchmark not found (Debian package libbenchmark-dev), gea_bench is not built")
  return()
endif()
message(STATUS "gea_bench: Google Benchmark found, gea_bench is built")
find_package(OpenMP QUIET)  # libtorch's exported targets name OpenMP::OpenMP_CXX
find_package(Torch QUIET)
find_package(faiss QUIET)
# oneDNN by its header and library: Debian's dnnl-config.cmake (2.6.3, built
# with the OpenCL GPU runtime) asks for the OpenCL headers with REQUIRED, which
# ends the configure on a machine without them, though the CPU library itself
# only needs libOpenCL.so.1 at run time.
find_path(GEA_BENCH_DNNL_INCLUDE_DIR oneapi/dnnl/dnnl.hpp)
find_library(GEA_BENCH_DNNL_LIBRARY NAMES dnnl)
if(GEA_BENCH_DNNL_INCLUDE_DIR AND GEA_BENCH_DNNL_LIBRARY AND OpenMP_CXX_FOUND)
  set(gea_bench_onednn ON)
else()
  set(gea_bench_onednn OFF)
endif()

if(Torch_FOUND)
  message(STATUS "gea_bench: libtorch found, measured as a peer")
else()
  message(STATUS "gea_bench: libtorch not found (Debian package libtorch-dev), peer cases skipped")
endif()
if(faiss_FOUND)
  message(STATUS "gea_bench: FAISS found, measured as a peer")
else()
  message(STATUS "gea_bench: FAISS not found (Debian package libfaiss-dev), peer cases skipped")
endif()
if(gea_bench_onednn)
  message(STATUS "gea_bench: oneDNN found (${GEA_BENCH_DNNL_LIBRARY}), measured as a peer")
else()
  message(STATUS "gea_bench: oneDNN not found (Debian package libdnnl-dev), peer cases skipped")
endif()
# gea_bench_cblas is the same program with gea's products routed to CBLAS; it
# doubles the compile time, so only an explicit target (benchmarks/run with
# CBLAS=1) builds it.
find_package(BLAS QUIET)

file(GLOB bench_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*.cpp")
function(gea_bench_binary target)
  add_executable(${target} ${ARGN} ${bench_sources})
  target_link_libraries(${target} PRIVATE gea::gea benchmark::benchmark)
  if(TARGET gea::vision)
    target_link_libraries(${target} PRIVATE gea::vision)
    target_compile_definitions(${target} PRIVATE GEA_BENCH_HAVE_VISION)
  endif()
  if(GEA_NATIVE)
    target_compile_options(${target} PRIVATE -march=native)
  endif()
  if(Torch_FOUND)
    target_link_libraries(${target} PRIVATE ${TORCH_LIBRARIES})
    target_compile_definitions(${target} PRIVATE GEA_BENCH_HAVE_TORCH)
  endif()
  if(faiss_FOUND)
    target_link_libraries(${target} PRIVATE faiss)
    target_compile_definitions(${target} PRIVATE GEA_BENCH_HAVE_FAISS)
  endif()
  if(gea_bench_onednn)
    # Debian's oneDNN runs on OpenMP (libgomp): main.cpp sets its thread count
    # with omp_set_num_threads(), so gea_bench links the runtime library, but
    # without -fopenmp, which would turn on Eigen's own OpenMP products in gea.
    target_include_directories(${target} SYSTEM PRIVATE ${GEA_BENCH_DNNL_INCLUDE_DIR})
    target_link_libraries(${target} PRIVATE ${GEA_BENCH_DNNL_LIBRARY} ${OpenMP_CXX_LIBRARIES})
    target_compile_definitions(${target} PRIVATE GEA_BENCH_HAVE_ONEDNN)
  endif()
endfunction()

gea_bench_binary(gea_bench)
if(BLAS_FOUND AND NOT GEA_USE_CBLAS)
  gea_bench_binary(gea_bench_cblas EXCLUDE_FROM_ALL)
  target_compile_definitions(gea_bench_cblas PRIVATE GEA_USE_CBLAS)
  target_link_libraries(gea_bench_cblas PRIVATE BLAS::BLAS)
endif()

