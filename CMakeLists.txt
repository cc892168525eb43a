cmake_minimum_required(VERSION 3.25)
project(vset VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

option(VSET_WERROR "Treat compiler warnings as errors" OFF)
option(VSET_BUILD_TESTS "Build the test suite" ON)
option(VSET_BUILD_BENCH "Build the benchmarks" ON)

# Every library and program gets the same warnings.
add_library(vset_warnings INTERFACE)
target_compile_options(vset_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor
                                               -Wold-style-cast -Woverloaded-virtual -Wimplicit-fallthrough)
if(VSET_WERROR)
  target_compile_options(vset_warnings INTERFACE -Werror)
endif()

find_package(PkgConfig REQUIRED)
find_package(Threads REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc)
find_package(glm REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(Boost REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)

# One library per folder, in data-flow order; each may use only the ones before it.
#   core -> config -> tracking -> drivers -> render -> sinks -> sim -> daemon
function(vset_library name folder)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/${folder}/*.cpp)
  list(FILTER sources EXCLUDE REGEX ".*_main\\.cpp$")
  add_library(${name} STATIC ${sources})
  target_include_directories(${name} PUBLIC ${CMAKE_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE vset_warnings)
  # The AVX2 versions of the hot row kernels (core/simd.hpp): only these files get -mavx2, and
  # the code picks them at run time where the CPU has AVX2.
  set(avx2_sources ${sources})
  list(FILTER avx2_sources INCLUDE REGEX ".*_avx2\\.cpp$")
  if(avx2_sources AND CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
    set_source_files_properties(${avx2_sources} PROPERTIES COMPILE_OPTIONS "-mavx2")
    target_compile_definitions(${name} PRIVATE VSET_AVX2_KERNELS=1)
  endif()
endfunction()

foreach(folder core config tracking drivers render sinks sim daemon)
  file(GLOB folder_sources ${CMAKE_SOURCE_DIR}/${folder}/*.cpp)
  if(folder_sources)
    add_subdirectory(${folder})
  endif()
endforeach()
add_subdirectory(tools)
add_subdirectory(packaging)  # install rules and the Debian package (cpack)

if(VSET_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(VSET_BUILD_BENCH)
  add_subdirectory(bench)
endif()
