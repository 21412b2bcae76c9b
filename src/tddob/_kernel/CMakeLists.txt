# The compiled closed loop (tddob._kernel._ext), built by scikit-build-core against the
# Pinocchio of the `pin` wheel (its cmeel prefix). Default flags only: no -march=native
# (Eigen's alignment must match the wheel's libpinocchio).
cmake_minimum_required(VERSION 3.18...3.31)
project(tddob_kernel LANGUAGES NONE)

# the project's robots (tddob/_robots of the wheel), whatever happens to the kernel
install(DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}/../../../robots/" DESTINATION tddob/_robots)

include(CheckLanguage)
check_language(CXX)
if(NOT CMAKE_CXX_COMPILER)
  message(WARNING "tddob: no working C++ compiler: the compiled loop is not built "
                  "(tddob runs on its Python loops)")
  return()
endif()
enable_language(CXX)

find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)
execute_process(COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
                OUTPUT_VARIABLE CMEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE
                COMMAND_ERROR_IS_FATAL ANY)
execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_VARIABLE NANOBIND_DIR OUTPUT_STRIP_TRAILING_WHITESPACE
                COMMAND_ERROR_IS_FATAL ANY)
list(PREPEND CMAKE_PREFIX_PATH "${CMEEL_PREFIX}" "${NANOBIND_DIR}")
find_package(nanobind CONFIG REQUIRED)
find_package(pinocchio CONFIG REQUIRED)

# NOMINSIZE: nanobind's default -Os would make Eigen's code several times slower
nanobind_add_module(_ext NB_STATIC NOMINSIZE kernel.cpp)
target_link_libraries(_ext PRIVATE pinocchio::pinocchio_default)
target_compile_features(_ext PRIVATE cxx_std_17)
# the wheel's libraries, found beside the module at run time (the cmeel.prefix folder two
# levels above tddob/_kernel, where the pin wheel installs them)
set_target_properties(_ext PROPERTIES INSTALL_RPATH "$ORIGIN/../../cmeel.prefix/lib")
install(TARGETS _ext LIBRARY DESTINATION tddob/_kernel)

# what the module was built against, read before it is loaded (tddob._kernel)
execute_process(COMMAND "${Python_EXECUTABLE}" -c
  "import importlib.metadata as m; print(m.version('libpinocchio') + ';' + m.version('cmeel-boost'))"
  OUTPUT_VARIABLE BUILT_AGAINST OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
list(GET BUILT_AGAINST 0 BUILT_LIBPINOCCHIO)
list(GET BUILT_AGAINST 1 BUILT_BOOST)
file(WRITE "${CMAKE_CURRENT_BINARY_DIR}/_build_info.py"
  "# written by CMake at build time\nLIBPINOCCHIO = \"${BUILT_LIBPINOCCHIO}\"\nCMEEL_BOOST = \"${BUILT_BOOST}\"\n")
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/_build_info.py" DESTINATION tddob/_kernel)
