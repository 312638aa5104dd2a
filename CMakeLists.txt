cmake_minimum_required(VERSION 3.18)
project(rubble VERSION 0.1.0 LANGUAGES C CXX)

# Release by default: the physics tests and benchmarks assume optimised code.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# A portable instruction-set default; -DRUBBLE_MARCH=native for the build machine.
# Results are bit-identical only between binaries built with the same flags.
set(RUBBLE_MARCH "x86-64-v3" CACHE STRING "value passed to -march (x86-64-v3, native, ...)")
option(RUBBLE_WERROR "treat warnings as errors" OFF)

add_compile_options(-Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
if(RUBBLE_WERROR)
    add_compile_options(-Werror)
endif()
if(RUBBLE_MARCH)
    add_compile_options(-march=${RUBBLE_MARCH})
endif()
# No -ffast-math: the determinism contract needs IEEE semantics and no
# reassociation. -fno-math-errno only drops errno from sqrt (results unchanged), so it
# can be vectorized.
add_compile_options(-ffp-contract=off -fno-math-errno)

# The libFuzzer build (fuzz/README.md, `make fuzz`): clang, every library instrumented for
# coverage and built with AddressSanitizer and UndefinedBehaviorSanitizer (which abort on
# their first report), so that the fuzz targets see the same code the command line runs.
option(RUBBLE_FUZZ "build the libFuzzer targets (fuzz_<target>; needs clang)" OFF)
if(RUBBLE_FUZZ)
    if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
        message(FATAL_ERROR "RUBBLE_FUZZ needs clang (CXX=clang++ CC=clang)")
    endif()
    add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all
                        -fno-omit-frame-pointer -g)
    add_link_options(-fsanitize=address,undefined)
endif()

# The engine is built at the Release level (-O3): it is where a run spends its time. The
# rest (database, pipeline, command line, tests, fuzz replays) spends its time in the engine,
# SQLite and the file system, and is built at RUBBLE_SUPPORT_OPT, which halves its compile
# time (no -ffast-math and no contraction anywhere, so no result changes: ARCHITECTURE.md
# "Build"). Empty: every target at the build type's level.
set(RUBBLE_SUPPORT_OPT "-O1" CACHE STRING "optimisation flag for the code outside the engine")
function(rubble_support_target target)
    if(RUBBLE_SUPPORT_OPT)
        target_compile_options(${target} PRIVATE ${RUBBLE_SUPPORT_OPT})
    endif()
endfunction()

# Unity builds (ARCHITECTURE.md "Build"): the pipeline and each test executable compiled in
# batches of 4 files, so that gtest, nlohmann-json, CLI11 and Eigen are parsed once a batch
# instead of once a file. With RUBBLE_SUPPORT_OPT, half the build's time.
option(RUBBLE_UNITY "build the pipeline and each test executable as unity batches" ON)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(SQLite3 REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(GTest REQUIRED)

# Source revision for `rubble --version` and result.json: generated at configure time and
# again at every build (cmake/revision.cmake), so that it follows the source.
set(RUBBLE_VERSION_HEADER ${CMAKE_BINARY_DIR}/generated/rubble/version.hpp)
set(RUBBLE_REVISION_ARGS -DSOURCE_DIR=${CMAKE_SOURCE_DIR} -DOUTPUT=${RUBBLE_VERSION_HEADER}
    -DPROJECT_VERSION=${PROJECT_VERSION} -P ${CMAKE_SOURCE_DIR}/cmake/revision.cmake)
execute_process(COMMAND ${CMAKE_COMMAND} ${RUBBLE_REVISION_ARGS})
add_custom_target(rubble_revision
    COMMAND ${CMAKE_COMMAND} ${RUBBLE_REVISION_ARGS}
    BYPRODUCTS ${RUBBLE_VERSION_HEADER}
    COMMENT "source revision")

# --- engine: the physics; links Eigen, OpenMP and (for its state files) HDF5 only.
file(GLOB RUBBLE_ENGINE_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/engine/*.cpp)
add_library(rubble_engine STATIC ${RUBBLE_ENGINE_SOURCES})
target_include_directories(rubble_engine PUBLIC ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)
target_link_libraries(rubble_engine PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX)
target_include_directories(rubble_engine PRIVATE ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
target_link_libraries(rubble_engine PRIVATE ${HDF5_C_LIBRARIES} ${HDF5_LIBRARIES})

# The pair loop once more for AVX-512 (engine/pair_loop.hpp): at the portable x86-64-v3
# default the engine picks this copy at run time on processors that have it. Same bits.
include(CheckCXXCompilerFlag)
check_cxx_compiler_flag(-march=x86-64-v4 RUBBLE_HAVE_MARCH_V4)
option(RUBBLE_AVX512_PAIR_LOOP "compile an AVX-512 copy of the pair loop, chosen at run time" ON)
if(RUBBLE_AVX512_PAIR_LOOP AND RUBBLE_HAVE_MARCH_V4 AND RUBBLE_MARCH STREQUAL "x86-64-v3")
    add_library(rubble_pair_loop_avx512 OBJECT engine/pair_loop.cpp)
    target_compile_options(rubble_pair_loop_avx512 PRIVATE -march=x86-64-v4)
    target_compile_definitions(rubble_pair_loop_avx512 PRIVATE RUBBLE_ISA_NS=isa_avx512 RUBBLE_KERNEL_NS=kernel_avx512)
    target_include_directories(rubble_pair_loop_avx512 PRIVATE ${CMAKE_SOURCE_DIR})
    target_link_libraries(rubble_pair_loop_avx512 PRIVATE Eigen3::Eigen OpenMP::OpenMP_CXX)
    target_sources(rubble_engine PRIVATE $<TARGET_OBJECTS:rubble_pair_loop_avx512>)
    # the corotating half kick likewise (engine/kick.hpp)
    add_library(rubble_kick_avx512 OBJECT engine/kick.cpp)
    target_compile_options(rubble_kick_avx512 PRIVATE -march=x86-64-v4)
    target_compile_definitions(rubble_kick_avx512 PRIVATE RUBBLE_ISA_NS=isa_avx512)
    target_include_directories(rubble_kick_avx512 PRIVATE ${CMAKE_SOURCE_DIR})
    target_link_libraries(rubble_kick_avx512 PRIVATE OpenMP::OpenMP_CXX)
    target_sources(rubble_engine PRIVATE $<TARGET_OBJECTS:rubble_kick_avx512>)
    target_compile_definitions(rubble_engine PUBLIC RUBBLE_AVX512_PAIR_LOOP=1)
endif()

# --- db: the results database; the only code that speaks SQL (and includes sqlite3.h).
file(GLOB RUBBLE_DB_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/db/*.cpp)
add_library(rubble_db STATIC ${RUBBLE_DB_SOURCES})
target_include_directories(rubble_db PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(rubble_db PUBLIC nlohmann_json::nlohmann_json PRIVATE SQLite::SQLite3)
rubble_support_target(rubble_db)

# --- pipeline: the only place that ties engine, scenes, files and the command line together.
file(GLOB_RECURSE RUBBLE_PIPELINE_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/pipeline/*.cpp)
list(FILTER RUBBLE_PIPELINE_SOURCES EXCLUDE REGEX ".*/main\\.cpp$")
add_library(rubble_pipeline STATIC ${RUBBLE_PIPELINE_SOURCES})
add_dependencies(rubble_pipeline rubble_revision)
target_link_libraries(rubble_pipeline PUBLIC rubble_engine rubble_db nlohmann_json::nlohmann_json CLI11::CLI11)
# tools/plot_*.py of this source tree, the last place `rubble report` and `render` look
target_compile_definitions(rubble_pipeline PRIVATE RUBBLE_TOOLS_DIR="${CMAKE_SOURCE_DIR}/tools")
rubble_support_target(rubble_pipeline)
set_target_properties(rubble_pipeline PROPERTIES UNITY_BUILD ${RUBBLE_UNITY} UNITY_BUILD_BATCH_SIZE 4)

add_executable(rubble pipeline/cli/main.cpp)
target_link_libraries(rubble PRIVATE rubble_pipeline)
rubble_support_target(rubble)
set_target_properties(rubble PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

# --- tests: one executable per label; file prefix gives the label.
enable_testing()
include(GoogleTest)
foreach(label unit integration validation)
    file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/${label}_*.cpp)
    if(sources)
        add_executable(test_${label} ${sources})
        target_link_libraries(test_${label} PRIVATE rubble_pipeline GTest::gtest GTest::gtest_main)
        rubble_support_target(test_${label})
        set_target_properties(test_${label} PROPERTIES UNITY_BUILD ${RUBBLE_UNITY} UNITY_BUILD_BATCH_SIZE 4)
        target_compile_definitions(test_${label} PRIVATE
            RUBBLE_BINARY="${CMAKE_BINARY_DIR}/rubble"
            RUBBLE_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
        gtest_discover_tests(test_${label}
            PROPERTIES LABELS ${label}
            DISCOVERY_TIMEOUT 60)
    endif()
endforeach()

# --- fuzz targets (fuzz/README.md): one fuzz/fuzz_<target>.cpp per parser of outside data.
# Every build replays each target's committed corpus and regression inputs through it
# (unit_fuzz_replay_<target>, fuzz/replay_main.cpp: a crash or an input over a second
# fails); -DRUBBLE_FUZZ=ON (clang) also builds the libFuzzer binaries, target `fuzz`.
file(GLOB RUBBLE_FUZZ_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/fuzz/fuzz_*.cpp)
if(RUBBLE_FUZZ)
    add_custom_target(fuzz)
endif()
add_library(rubble_fuzz_replay_main OBJECT ${CMAKE_SOURCE_DIR}/fuzz/replay_main.cpp)
rubble_support_target(rubble_fuzz_replay_main)
foreach(source ${RUBBLE_FUZZ_SOURCES})
    get_filename_component(name ${source} NAME_WE)
    string(REGEX REPLACE "^fuzz_" "" target ${name})
    add_executable(fuzz_replay_${target} ${source} $<TARGET_OBJECTS:rubble_fuzz_replay_main>)
    target_link_libraries(fuzz_replay_${target} PRIVATE rubble_pipeline)
    rubble_support_target(fuzz_replay_${target})
    set_target_properties(fuzz_replay_${target} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
    add_test(NAME unit_fuzz_replay_${target}
        COMMAND fuzz_replay_${target} --max-seconds 1
            ${CMAKE_SOURCE_DIR}/fuzz/corpus/${target} ${CMAKE_SOURCE_DIR}/fuzz/regressions/${target})
    set_tests_properties(unit_fuzz_replay_${target} PROPERTIES LABELS unit TIMEOUT 120)
    if(RUBBLE_FUZZ)
        add_executable(fuzz_${target} ${source})
        target_link_libraries(fuzz_${target} PRIVATE rubble_pipeline)
        target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
        set_target_properties(fuzz_${target} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
        add_dependencies(fuzz fuzz_${target})
    endif()
endforeach()

# --- a real single-node Slurm (tools/local-slurm) for `rubble sweep submit --slurm` (issue 9)
add_test(NAME integration_slurm
    COMMAND ${CMAKE_SOURCE_DIR}/tests/integration_slurm.sh ${CMAKE_BINARY_DIR}/rubble ${CMAKE_SOURCE_DIR})
# COST: ctest -j starts it first (a clean build has no cost data): it mostly waits on Slurm
# and its one long run, about a minute, beside the rest of the suite instead of after it.
set_tests_properties(integration_slurm PROPERTIES LABELS integration TIMEOUT 900 COST 1000)

# --- bench step --ball warns when its ball came apart (a scene without cohesion)
add_test(NAME integration_bench_ball
    COMMAND ${CMAKE_SOURCE_DIR}/tests/integration_bench_ball.sh ${CMAKE_BINARY_DIR}/rubble ${CMAKE_SOURCE_DIR})
set_tests_properties(integration_bench_ball PROPERTIES LABELS integration TIMEOUT 120)

# --- bench/same_code.sh (do two builds run the step's hot loops on the same instructions?)
# finds this build's objects and tells a changed one from the rest
add_test(NAME integration_same_code
    COMMAND ${CMAKE_SOURCE_DIR}/tests/integration_same_code.sh ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR})
set_tests_properties(integration_same_code PROPERTIES LABELS integration TIMEOUT 120)

# --- bench/ab_pair_loop (two revisions' pair loops in one process) keeps compiling and runs.
# An optimisation tool, not part of the product's suite: registered only with
# -DRUBBLE_BENCH_TOOL_TESTS=ON (about 2-4 minutes: it builds two pair loops).
option(RUBBLE_BENCH_TOOL_TESTS "Register the test that keeps bench/ab_pair_loop compiling" OFF)
if(RUBBLE_BENCH_TOOL_TESTS)
    add_test(NAME integration_ab_pair_loop
        COMMAND ${CMAKE_SOURCE_DIR}/tests/integration_ab_pair_loop.sh ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR})
    set_tests_properties(integration_ab_pair_loop PROPERTIES LABELS integration TIMEOUT 600)
endif()
