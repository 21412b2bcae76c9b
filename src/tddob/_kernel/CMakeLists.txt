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
find_package(Threads REQUIRED)  # run_arms: a batch's arms on std::threads
target_link_libraries(_ext PRIVATE pinocchio::pinocchio_default Threads::Threads)
target_compile_features(_ext PRIVATE cxx_std_17)
# the wheel's libraries, found beside the module at run time (the cmeel.prefix folder two
# levels above tddob/_kernel, where the pin wheel installs them)
set_target_properties(_ext PROPERTIES INSTALL_RPATH "$ORIGIN/../../cmeel.prefix/lib")
install(TARGETS _ext LIBRARY DESTINATION tddob/_kernel)

# what the module was built against, read before it is loaded (tddob._kernel), and how
# long this build of it took (compile and link: a target that always runs before the
# module's compile stamps the start; the module's post-build step writes the file)
execute_process(COMMAND "${Python_EXECUTABLE}" -c
  "import importlib.metadata as m; print(m.version('libpinocchio') + ';' + m.version('cmeel-boost'))"
  OUTPUT_VARIABLE BUILT_AGAINST OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
list(GET BUILT_AGAINST 0 BUILT_LIBPINOCCHIO)
list(GET BUILT_AGAINST 1 BUILT_BOOST)
set(BUILD_START "${CMAKE_CURRENT_BINARY_DIR}/_build_start")
set(BUILD_INFO "${CMAKE_CURRENT_BINARY_DIR}/_build_info.py")
add_custom_target(tddob_build_start
  COMMAND "${Python_EXECUTABLE}" -c
    "import sys, time; open(sys.argv[1], 'w').write(repr(time.time()))" "${BUILD_START}"
  VERBATIM)
add_dependencies(_ext tddob_build_start)
add_custom_command(TARGET _ext POST_BUILD
  COMMAND "${Python_EXECUTABLE}" -c
    "import sys, time; open(sys.argv[1], 'w').write('# written by CMake at build time\\nLIBPINOCCHIO = %r\\nCMEEL_BOOST = %r\\nBUILD_SECONDS = %.1f\\n' % (sys.argv[2], sys.argv[3], time.time() - float(open(sys.argv[4]).read())))"
    "${BUILD_INFO}" "${BUILT_LIBPINOCCHIO}" "${BUILT_BOOST}" "${BUILD_START}"
  VERBATIM)
install(FILES "${BUILD_INFO}" DESTINATION tddob/_kernel)
