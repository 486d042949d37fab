# libFuzzer targets for the parsers of untrusted bytes, built on their own (configure with
# -DCROSSGAIT_FUZZ=ON and clang; scripts/fuzz.sh does both): only the parser sources, compiled
# with AddressSanitizer and UndefinedBehaviorSanitizer. Included from the top-level
# CMakeLists.txt after it has found OpenCV, yaml-cpp, zstd, lz4, ROS 1's rosbag and LibTorch;
# only the checkpoint reader's targets link LibTorch (Debian's, not instrumented: the sanitizers
# and the coverage cover our sources).
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "CROSSGAIT_FUZZ needs clang (libFuzzer): configure with "
                      "-DCMAKE_CXX_COMPILER=clang++-14 -DCMAKE_C_COMPILER=clang-14, or run scripts/fuzz.sh")
endif()

# Sanitizers everywhere; -fsanitize=fuzzer-no-link instruments the parsers for coverage.
set(FUZZ_FLAGS -fsanitize=address,undefined,fuzzer-no-link -fno-sanitize-recover=undefined
    -fno-omit-frame-pointer -g -O1)
add_library(crossgait_parsers STATIC
  crossgait/data/recording.cpp
  crossgait/data/mcap_reader.cpp
  crossgait/data/ros2_messages.cpp
  crossgait/data/ros1_bag_reader.cpp
  crossgait/data/ros1_messages.cpp
  crossgait/data/manifest.cpp
  crossgait/data/csv_recording.cpp
  crossgait/config/config.cpp
  crossgait/config/methods.cpp
  crossgait/util/atomic_file.cpp
  "${PRESET_SOURCE}")
target_include_directories(crossgait_parsers PUBLIC "${CMAKE_SOURCE_DIR}" "${CMAKE_BINARY_DIR}/generated")
target_include_directories(crossgait_parsers SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS} ${ROS1_INCLUDE_DIRS})
target_compile_options(crossgait_parsers PUBLIC ${FUZZ_FLAGS})
# libcsv (Debian libcsv-dev), as the main build finds it.
find_path(LIBCSV_INCLUDE_DIR csv.h REQUIRED)
find_library(LIBCSV_LIBRARY csv REQUIRED)
target_link_libraries(crossgait_parsers PUBLIC ${OpenCV_LIBS} yaml-cpp PkgConfig::ZSTD PkgConfig::LZ4
                      ${ROS1_LIBRARIES} ${LIBCSV_LIBRARY})

# The checkpoint reader (pickle machine, torch archives) and what it needs of LibTorch.
add_library(crossgait_checkpoint_parsers STATIC
  crossgait/checkpoint/pickle_reader.cpp
  crossgait/checkpoint/state_dict_io.cpp)
target_link_libraries(crossgait_checkpoint_parsers PUBLIC crossgait_parsers ${TORCH_LIBRARIES})
# C++17 here: clang 14 cannot compile LibTorch 1.13's headers as C++20 against libstdc++ 12
# (std::vector of the incomplete c10::IValue in a constexpr destructor).
set_target_properties(crossgait_checkpoint_parsers PROPERTIES CXX_STANDARD 17)

set(CROSSGAIT_FUZZ_TARGETS recording image_decode manifest csv config pickle torch_archive)
set(fuzz_source_recording crossgait/data/recording_fuzz.cpp)
set(fuzz_source_image_decode crossgait/data/image_decode_fuzz.cpp)
set(fuzz_source_manifest crossgait/data/manifest_fuzz.cpp)
set(fuzz_source_csv crossgait/data/csv_fuzz.cpp)
set(fuzz_source_config crossgait/config/config_fuzz.cpp)
set(fuzz_source_pickle crossgait/checkpoint/pickle_fuzz.cpp)
set(fuzz_source_torch_archive crossgait/checkpoint/torch_archive_fuzz.cpp)
set(fuzz_library_pickle crossgait_checkpoint_parsers)
set(fuzz_library_torch_archive crossgait_checkpoint_parsers)
foreach(target IN LISTS CROSSGAIT_FUZZ_TARGETS)
  add_executable(fuzz_${target} ${fuzz_source_${target}})
  if(NOT fuzz_library_${target})
    set(fuzz_library_${target} crossgait_parsers)
  endif()
  target_link_libraries(fuzz_${target} PRIVATE ${fuzz_library_${target}})
  if(fuzz_library_${target} STREQUAL "crossgait_checkpoint_parsers")
    set_target_properties(fuzz_${target} PROPERTIES CXX_STANDARD 17)
  endif()
  target_link_options(fuzz_${target} PRIVATE -fsanitize=address,undefined,fuzzer)
endforeach()
