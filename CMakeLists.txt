# The emulator's physics kernel as the extension module sim_backend._kernel, built by
# scikit-build-core when the package is installed (pip install ., pip install -e ., pip wheel .):
#   sim_backend/kernel.cpp            the physics (Pinocchio, header-only; no Python)
#   sim_backend/_kernel_bindings.cpp  the Python module (nanobind; no Pinocchio)
# Pinocchio's, Eigen's and Boost's headers come from the cmeel wheels that pyproject.toml's
# build requirements install (libpinocchio, the pin wheel's C++ part, and cmeel-eigen):
# site-packages/cmeel.prefix/include. Override with -DHIL_CMEEL_PREFIX=... (a prefix holding
# include/pinocchio and include/eigen3).
cmake_minimum_required(VERSION 3.18...3.31)
project(hil_kernel LANGUAGES NONE)

# No compiler: say so in one line, before anything else fails on it.
include(CheckLanguage)
check_language(CXX)
if(NOT CMAKE_CXX_COMPILER)
  message(FATAL_ERROR " hil: building the emulator's physics kernel needs a C++17 compiler: apt install g++ (or set CXX), or install a prebuilt wheel")
endif()
enable_language(CXX)

find_package(Python 3.10 COMPONENTS Interpreter Development.Module)
if(NOT Python_Development.Module_FOUND)
  message(FATAL_ERROR " hil: building the emulator's physics kernel needs the Python headers (Python.h) of ${Python_EXECUTABLE}: apt install python3-dev, or install a prebuilt wheel")
endif()
if(NOT nanobind_DIR)
  execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                  OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE)
endif()
find_package(nanobind CONFIG REQUIRED)

# The cmeel prefix: site-packages/cmeel.prefix of the Python that builds (its sys.path).
if(NOT HIL_CMEEL_PREFIX)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c
      "import os, sys; print(';'.join(os.path.join(p, 'cmeel.prefix') for p in sys.path if os.path.isdir(os.path.join(p, 'cmeel.prefix'))))"
    OUTPUT_VARIABLE _hil_prefixes OUTPUT_STRIP_TRAILING_WHITESPACE)
else()
  set(_hil_prefixes "${HIL_CMEEL_PREFIX}")
endif()
set(_hil_hints)
foreach(p IN LISTS _hil_prefixes)
  list(APPEND _hil_hints "${p}/include")
endforeach()
find_path(HIL_PINOCCHIO_INCLUDE_DIR pinocchio/multibody.hpp HINTS ${_hil_hints})
find_path(HIL_EIGEN_INCLUDE_DIR Eigen/Core HINTS ${_hil_hints} PATH_SUFFIXES eigen3)
find_path(HIL_BOOST_INCLUDE_DIR boost/variant.hpp HINTS ${_hil_hints})
if(NOT HIL_PINOCCHIO_INCLUDE_DIR OR NOT HIL_EIGEN_INCLUDE_DIR OR NOT HIL_BOOST_INCLUDE_DIR)
  message(FATAL_ERROR " hil: no Pinocchio/Eigen/Boost headers (pip install libpinocchio cmeel-eigen, or set HIL_CMEEL_PREFIX); looked in: ${_hil_hints}")
endif()
message(STATUS "hil: Pinocchio headers ${HIL_PINOCCHIO_INCLUDE_DIR}, Eigen ${HIL_EIGEN_INCLUDE_DIR}")

# The physics, alone: its own flags (-O3, no debug info, ISO C++17: no FP contraction that
# gnu++17 would allow on some targets, so the numbers are the same everywhere), hidden symbols
# (its Pinocchio instances never meet libpinocchio's, loaded by the pin module in the same
# process). Pinocchio header-only, with the compile definitions its CMake exports
# (lib/cmake/pinocchio/pinocchioTargets.cmake) less PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION:
# inlined, aba is 25 % faster than libpinocchio_default's instance.
add_library(hil_kernel_physics OBJECT sim_backend/kernel.cpp)
target_include_directories(hil_kernel_physics SYSTEM PRIVATE
  ${HIL_PINOCCHIO_INCLUDE_DIR} ${HIL_EIGEN_INCLUDE_DIR} ${HIL_BOOST_INCLUDE_DIR})
target_compile_definitions(hil_kernel_physics PRIVATE
  NDEBUG BOOST_MPL_LIMIT_LIST_SIZE=30 BOOST_MPL_LIMIT_VECTOR_SIZE=30
  BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS)
target_compile_options(hil_kernel_physics PRIVATE
  $<$<CXX_COMPILER_ID:GNU,Clang,AppleClang>:-O3 -g0>)
set_target_properties(hil_kernel_physics PROPERTIES
  CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON CXX_EXTENSIONS OFF
  POSITION_INDEPENDENT_CODE ON CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)

# The Python module: nanobind (static libnanobind, size-optimised, stripped), linked with it.
nanobind_add_module(_kernel NB_STATIC sim_backend/_kernel_bindings.cpp)
target_link_libraries(_kernel PRIVATE hil_kernel_physics)
set_target_properties(_kernel PROPERTIES CXX_EXTENSIONS OFF)
install(TARGETS _kernel LIBRARY DESTINATION sim_backend)

# The control tick's own Python, compiled (Cython, pure-Python mode: these same .py files, no
# Cython syntax; the classes a .pxd beside a module declares become extension types, their
# members typed `object`: every value stays a Python object, so every result is the
# interpreter's, bit for bit). A wheel gets it by default (pip install ., pip wheel .): the
# offline loop runs about 1.5x faster (bench/bench_offline.py). An editable install does not:
# there the package's .py files are what runs, so an edit takes effect without a rebuild (the
# compiled module would shadow it). -DHIL_COMPILE_TICK=ON|OFF overrides either
# (pip install -C cmake.define.HIL_COMPILE_TICK=OFF .). Why: docs/design.md, "Speed". A module
# not on the list runs as Python, as does everything when this is off; tests/wheel/ checks a
# wheel's hop against the editable install's, bit for bit.
if(SKBUILD_STATE STREQUAL "wheel")
  set(_hil_compile_tick_default ON)
else()
  set(_hil_compile_tick_default OFF)
endif()
option(HIL_COMPILE_TICK "compile the control tick's Python modules with Cython" ${_hil_compile_tick_default})
set(HIL_TICK_MODULES
  hil/run.py hil/loop.py hil/estimation.py hil/sequence.py hil/hop.py hil/control.py hil/model.py
  hil/planning.py hil/telemetry.py
  drivers/bus.py drivers/safety.py drivers/motor.py drivers/protocols/base.py drivers/protocols/mit.py
  sim_backend/server.py sim_backend/motor.py sim_backend/plant.py sim_backend/truth.py)
# not sim_backend/kernel.py: `python -m sim_backend.kernel` (the kernel's check, cibuildwheel's
# test-command) needs its code object, which a compiled module has not; its per-tick work is C++
if(HIL_COMPILE_TICK)
  check_language(C)
  if(NOT CMAKE_C_COMPILER)
    message(FATAL_ERROR " hil: compiling the control tick's modules needs a C compiler: apt install gcc (or set CC), or build with -C cmake.define.HIL_COMPILE_TICK=OFF")
  endif()
  enable_language(C)
  file(GLOB HIL_TICK_PXD CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/hil/*.pxd"
       "${CMAKE_CURRENT_SOURCE_DIR}/drivers/*.pxd" "${CMAKE_CURRENT_SOURCE_DIR}/drivers/protocols/*.pxd"
       "${CMAKE_CURRENT_SOURCE_DIR}/sim_backend/*.pxd")
  foreach(src IN LISTS HIL_TICK_MODULES)
    string(REGEX REPLACE "\\.py$" "" _mod "${src}")        # hil/run
    string(REPLACE "/" "." _dotted "${_mod}")                # hil.run
    string(REPLACE "/" "_" _target "tick_${_mod}")           # tick_hil_run
    get_filename_component(_name "${_mod}" NAME)
    get_filename_component(_dir "${_mod}" DIRECTORY)
    set(_c "${CMAKE_CURRENT_BINARY_DIR}/cython/${_target}.c")
    # the .pxd files (the modules' extension types) are Cython's input too: its own, and the
    # ones it cimports (sim_backend/server.pxd takes motor.pxd's Device)
    set(_deps "${CMAKE_CURRENT_SOURCE_DIR}/${src}" ${HIL_TICK_PXD})
    add_custom_command(OUTPUT "${_c}"
      COMMAND "${Python_EXECUTABLE}" -m cython -3 --module-name "${_dotted}"
              -X annotation_typing=False -o "${_c}" "${CMAKE_CURRENT_SOURCE_DIR}/${src}"
      DEPENDS ${_deps} VERBATIM)
    Python_add_library(${_target} MODULE WITH_SOABI "${_c}")
    # built in its package's directory: two packages' modules may share a name (motor)
    set_target_properties(${_target} PROPERTIES OUTPUT_NAME "${_name}"
                          LIBRARY_OUTPUT_DIRECTORY "${CMAKE_CURRENT_BINARY_DIR}/tick/${_dir}")
    # -O1: the code is calls into the interpreter, -O2 buys little and doubles the compile;
    # no FP contraction (a fused multiply-add would change a result's last bit on aarch64)
    target_compile_options(${_target} PRIVATE
      $<$<C_COMPILER_ID:GNU,Clang,AppleClang>:-O1 -g0 -ffp-contract=off>)
    install(TARGETS ${_target} LIBRARY DESTINATION "${_dir}")
  endforeach()
  message(STATUS "hil: the control tick's modules compiled (HIL_COMPILE_TICK=ON)")
endif()

# The configs (the default leg, the catalogue, the stands, the sweep specs) ship in the wheel as
# hil/_config: a wheel installed without the source tree still runs `hil demo` (hil.config's
# DEFAULT_CONFIG prefers the tree's config/ where there is one).
install(DIRECTORY config/ DESTINATION hil/_config FILES_MATCHING PATTERN "*.toml" PATTERN "*.urdf")
