# FindgeaHDF5: HDF5's C library as the imported target geaHDF5::hdf5, found by
# its header and library. CMake's FindHDF5 runs HDF5's compiler wrappers and
# needs the C language enabled in the project that calls it; gea and its
# consumers may enable CXX alone. Installed with gea's package files, so that
# gea::hdf5 finds HDF5 again on the consumer's machine.
#
# Result variable: geaHDF5_FOUND. Cache variables, to point it at another
# HDF5: geaHDF5_INCLUDE_DIR, geaHDF5_LIBRARY.
find_path(geaHDF5_INCLUDE_DIR hdf5.h PATH_SUFFIXES hdf5/serial hdf5)
find_library(geaHDF5_LIBRARY NAMES hdf5_serial hdf5 PATH_SUFFIXES hdf5/serial)
mark_as_advanced(geaHDF5_INCLUDE_DIR geaHDF5_LIBRARY)

include(FindPackageHandleStandardArgs)
find_package_handle_standard_args(geaHDF5
  REQUIRED_VARS geaHDF5_LIBRARY geaHDF5_INCLUDE_DIR)

if(geaHDF5_FOUND AND NOT TARGET geaHDF5::hdf5)
  add_library(geaHDF5::hdf5 UNKNOWN IMPORTED)
  set_target_properties(geaHDF5::hdf5 PROPERTIES
    IMPORTED_LOCATION "${geaHDF5_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${geaHDF5_INCLUDE_DIR}")
endif()
