cmake_minimum_required(VERSION 3.22)
project(crossgait VERSION 0.1.0 LANGUAGES C CXX)  # C: FindHDF5 probes with a C compiler

option(CROSSGAIT_BUILD_TESTS "Build the GoogleTest suite" ON)
option(CROSSGAIT_BUILD_BENCHMARKS "Build the Google Benchmark targets" ON)
option(CROSSGAIT_WERROR "Treat compiler warnings as errors (CI)" OFF)
option(CROSSGAIT_SANITIZE "Build with address and undefined-behaviour sanitizers" OFF)
option(CROSSGAIT_FUZZ "Build only the parsers' libFuzzer targets (clang; scripts/fuzz.sh)" OFF)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()

# Presets are YAML files in presets/, embedded so the tool works from any directory.
set(CROSSGAIT_PRESETS paper small)
set(PRESET_SOURCE "${CMAKE_BINARY_DIR}/generated/crossgait/config/presets_data.cpp")
set(PRESET_BODY "")
foreach(preset IN LISTS CROSSGAIT_PRESETS)
  file(READ "${CMAKE_SOURCE_DIR}/presets/${preset}.yaml" text)
  string(APPEND PRESET_BODY "    {\"${preset}\", R\"__yaml__(${text})__yaml__\"},\n")
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${CMAKE_SOURCE_DIR}/presets/${preset}.yaml")
endforeach()
configure_file(cmake/presets_data.cpp.in "${PRESET_SOURCE}" @ONLY)
configure_file(cmake/version.h.in "${CMAKE_BINARY_DIR}/generated/crossgait/version.h" @ONLY)
configure_file(cmake/source_dir.h.in "${CMAKE_BINARY_DIR}/generated/crossgait/source_dir.h" @ONLY)

find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)
find_package(yaml-cpp REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(LZ4 REQUIRED IMPORTED_TARGET liblz4)
# ROS 1 from Debian: `pkg-config rosbag` resolves to ROS 2's pluginlib there, so the rosbag
# storage library and what its headers include are found by name.
find_path(ROSBAG_INCLUDE_DIR rosbag/bag.h REQUIRED)
set(ROS1_INCLUDE_DIRS ${ROSBAG_INCLUDE_DIR} /usr/include/pluginlib /usr/include/class_loader
    /usr/include/rcpputils /usr/include/rcutils /usr/include/ament_index_cpp)
foreach(lib rosbag_storage roslz4 bz2 roscpp_serialization rostime cpp_common console_bridge
            boost_filesystem)
  find_library(ROS1_LIB_${lib} ${lib} REQUIRED)
  list(APPEND ROS1_LIBRARIES ${ROS1_LIB_${lib}})
endforeach()

find_package(Torch REQUIRED)
# The parsers' fuzz targets need only what is found above (LibTorch for the checkpoint reader).
if(CROSSGAIT_FUZZ)
  include(cmake/fuzz.cmake)
  return()
endif()

find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C CXX)
# oneDNN, the copy LibTorch itself links (Debian's libdnnl): the vision encoder's bf16/int8 path.
find_package(dnnl CONFIG REQUIRED)
# libgomp (LibTorch's OpenMP): the engine sets each of its threads' team size.
find_package(OpenMP REQUIRED)
# libsvm (Debian libsvm-dev) for Table I's support-vector classifier; no CMake or pkg-config file.
find_path(LIBSVM_INCLUDE_DIR libsvm/svm.h REQUIRED)
find_library(LIBSVM_LIBRARY svm REQUIRED)
# libcsv (Debian libcsv-dev): CSV recordings; no CMake or pkg-config file either.
find_path(LIBCSV_INCLUDE_DIR csv.h REQUIRED)
find_library(LIBCSV_LIBRARY csv REQUIRED)
# Debian's python3-torch is installed for /usr/bin/python3; a pyenv python first on PATH lacks it.
set(CROSSGAIT_PYTHON "/usr/bin/python3" CACHE FILEPATH "Python with PyTorch, for the parity tests")

# Warnings apply to our code only; dependency headers come in as SYSTEM includes.
set(CROSSGAIT_WARNINGS -Wall -Wextra -Wpedantic -Wno-unused-parameter)
if(CROSSGAIT_WERROR)
  list(APPEND CROSSGAIT_WARNINGS -Werror)
endif()
if(CROSSGAIT_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()


add_library(crossgait
  crossgait/config/config.cpp
  crossgait/config/methods.cpp
  "${PRESET_SOURCE}"
  crossgait/gait/dynamic_window.cpp
  crossgait/checkpoint/state_dict_io.cpp
  crossgait/checkpoint/pickle_reader.cpp
  crossgait/models/vit_mae.cpp
  crossgait/models/causal_cnn.cpp
  crossgait/models/triplet_loss.cpp
  crossgait/models/fusion.cpp
  crossgait/models/cross_attention_fusion.cpp
  crossgait/models/mlp_fusion.cpp
  crossgait/models/sterling_fusion.cpp
  crossgait/models/projection_head.cpp
  crossgait/models/regressor.cpp
  crossgait/models/supcon_loss.cpp
  crossgait/models/vicreg_loss.cpp
  crossgait/models/model_summary.cpp
  crossgait/data/image_preprocess.cpp
  crossgait/data/image_crop.cpp
  crossgait/data/recording.cpp
  crossgait/data/ros1_bag_reader.cpp
  crossgait/data/ros1_bag_writer.cpp
  crossgait/data/ros1_messages.cpp
  crossgait/data/mcap_reader.cpp
  crossgait/data/mcap_writer.cpp
  crossgait/data/ros2_messages.cpp
  crossgait/data/manifest.cpp
  crossgait/data/csv_recording.cpp
  crossgait/data/synchroniser.cpp
  crossgait/data/dataset.cpp
  crossgait/data/importer.cpp
  crossgait/gait/gait_cost.cpp
  crossgait/util/npy.cpp
  crossgait/util/atomic_file.cpp
  crossgait/util/system_info.cpp
  crossgait/util/loopback_port.cpp
  crossgait/util/heap_reuse.cpp
  crossgait/train/training_data.cpp
  crossgait/bundle/model_bundle.cpp
  crossgait/train/mae_figure.cpp
  crossgait/train/trainer.cpp
  crossgait/train/distributed.cpp
  crossgait/train/checkpoint.cpp
  crossgait/train/optimiser.cpp
  crossgait/train/embeddings.cpp
  crossgait/train/metrics_log.cpp
  crossgait/train/training_plot.cpp
  crossgait/util/line_plot.cpp
  crossgait/runtime/proprioception_buffer.cpp
  crossgait/runtime/engine.cpp
  crossgait/runtime/vision_inference.cpp
  crossgait/runtime/vision_kernels.cpp
  crossgait/runtime/dnnl_support.cpp
  crossgait/runtime/tick_network.cpp
  crossgait/runtime/caching_allocator.cpp
)
add_library(crossgait::crossgait ALIAS crossgait)
target_include_directories(crossgait PUBLIC
  "$<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}>"
  "$<BUILD_INTERFACE:${CMAKE_BINARY_DIR}/generated>")
target_link_libraries(crossgait PUBLIC ${TORCH_LIBRARIES} ${OpenCV_LIBS} yaml-cpp spdlog::spdlog
  ${HDF5_LIBRARIES} PkgConfig::ZSTD PkgConfig::LZ4 ${ROS1_LIBRARIES} ${CMAKE_DL_LIBS})
target_link_libraries(crossgait PRIVATE DNNL::dnnl ${OpenMP_CXX_LIBRARIES} ${LIBCSV_LIBRARY})
target_include_directories(crossgait SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS}
  ${ROS1_INCLUDE_DIRS})
target_compile_options(crossgait PRIVATE ${CROSSGAIT_WARNINGS})
# The int8 quantisation splits its loops over the calling thread's OpenMP team.
set_source_files_properties(crossgait/runtime/vision_kernels.cpp PROPERTIES COMPILE_OPTIONS "${OpenMP_CXX_FLAGS}")
# One precompiled header serves the library, the tool, the tests and the benchmarks.
target_precompile_headers(crossgait PRIVATE <torch/torch.h> <vector> <string> <memory>)
# Sources that do not use LibTorch compile faster without its header.
set_source_files_properties(
  crossgait/config/config.cpp crossgait/config/methods.cpp crossgait/gait/dynamic_window.cpp crossgait/gait/gait_cost.cpp
  crossgait/data/image_crop.cpp crossgait/data/recording.cpp crossgait/data/ros1_bag_reader.cpp
  crossgait/data/ros1_bag_writer.cpp crossgait/data/ros1_messages.cpp crossgait/data/mcap_reader.cpp crossgait/data/ros2_messages.cpp
  crossgait/data/manifest.cpp
  crossgait/data/synchroniser.cpp crossgait/data/dataset.cpp crossgait/data/importer.cpp
  crossgait/util/npy.cpp crossgait/util/atomic_file.cpp crossgait/train/metrics_log.cpp crossgait/runtime/vision_kernels.cpp
  crossgait/runtime/dnnl_support.cpp
  crossgait/train/training_plot.cpp crossgait/util/line_plot.cpp
  crossgait/runtime/proprioception_buffer.cpp crossgait/runtime/caching_allocator.cpp
  PROPERTIES SKIP_PRECOMPILE_HEADERS ON)

# The MuJoCo simulator (crossgait/sim): its own library, so MuJoCo's and EGL's headers and
# flags stay out of every other translation unit; no LibTorch, no precompiled header.
find_package(mujoco REQUIRED)
find_package(OpenGL REQUIRED COMPONENTS EGL OpenGL)
add_library(crossgait_sim STATIC
  crossgait/sim/terrain.cpp
  crossgait/sim/robot.cpp
  crossgait/sim/gait_controller.cpp
  crossgait/sim/simulator.cpp
  crossgait/sim/world_builder.cpp
  crossgait/sim/gait_source.cpp
  crossgait/sim/scenario.cpp
  crossgait/sim/collect.cpp
)
add_library(crossgait::sim ALIAS crossgait_sim)
target_link_libraries(crossgait_sim PUBLIC crossgait::crossgait PRIVATE mujoco::mujoco OpenGL::EGL OpenGL::OpenGL)
target_compile_options(crossgait_sim PRIVATE ${CROSSGAIT_WARNINGS})

# The evaluation (crossgait/eval): Table I on the trained models, Table II in the simulator with
# the runtime engine as a gait source; libsvm links only here.
add_library(crossgait_eval STATIC
  crossgait/eval/svc.cpp
  crossgait/eval/window_features.cpp
  crossgait/eval/metrics.cpp
  crossgait/eval/confusion_plot.cpp
  crossgait/eval/embedding_report.cpp
  crossgait/eval/embedding_eval.cpp
  crossgait/eval/engine_gait_source.cpp
  crossgait/eval/baselines.cpp
  crossgait/eval/scenario_eval.cpp
  crossgait/eval/scenario_results.cpp
  crossgait/eval/scenario_report.cpp
)
add_library(crossgait::eval ALIAS crossgait_eval)
target_link_libraries(crossgait_eval PUBLIC crossgait::sim PRIVATE ${LIBSVM_LIBRARY})
target_include_directories(crossgait_eval SYSTEM PRIVATE ${LIBSVM_INCLUDE_DIR})
target_compile_options(crossgait_eval PRIVATE ${CROSSGAIT_WARNINGS})
target_precompile_headers(crossgait_eval REUSE_FROM crossgait)
set_source_files_properties(
  crossgait/eval/svc.cpp crossgait/eval/metrics.cpp crossgait/eval/confusion_plot.cpp
  crossgait/eval/embedding_report.cpp crossgait/eval/baselines.cpp crossgait/eval/scenario_eval.cpp
  crossgait/eval/scenario_results.cpp crossgait/eval/scenario_report.cpp
  PROPERTIES SKIP_PRECOMPILE_HEADERS ON)

# The ROS 1 node (crossgait/ros): its own library, so roscpp and what it needs link only into
# the tool and the tests. Found by name, like the bag libraries above.
foreach(lib roscpp rosconsole xmlrpcpp topic_tools boost_system boost_thread)
  find_library(ROSCPP_LIB_${lib} ${lib} REQUIRED)
  list(APPEND ROSCPP_LIBRARIES ${ROSCPP_LIB_${lib}})
endforeach()
# What both nodes report (health, diagnostics values, the tick log), free of either middleware.
add_library(crossgait_node_status STATIC crossgait/ros/node_status.cpp)
target_link_libraries(crossgait_node_status PUBLIC crossgait::crossgait)
target_compile_options(crossgait_node_status PRIVATE ${CROSSGAIT_WARNINGS})
target_precompile_headers(crossgait_node_status REUSE_FROM crossgait)
add_library(crossgait_ros STATIC crossgait/ros/node.cpp)
add_library(crossgait::ros ALIAS crossgait_ros)
target_link_libraries(crossgait_ros PUBLIC crossgait::crossgait crossgait_node_status ${ROSCPP_LIBRARIES})
target_compile_options(crossgait_ros PRIVATE ${CROSSGAIT_WARNINGS})
target_precompile_headers(crossgait_ros REUSE_FROM crossgait)

# The ROS 2 node (crossgait/ros/ros2_node): Eclipse Cyclone DDS (Debian cyclonedds-dev), private
# to this library as roscpp is to the one above; idlc (cyclonedds-tools) generates the ROS 2
# message types from crossgait/ros/ros2_msgs.idl.
find_package(CycloneDDS REQUIRED)
idlc_generate(TARGET crossgait_ros2_msgs FILES crossgait/ros/ros2_msgs.idl WARNINGS no-implicit-extensibility)
add_library(crossgait_ros2 STATIC crossgait/ros/ros2_node.cpp crossgait/ros/ros2_replay.cpp)
add_library(crossgait::ros2 ALIAS crossgait_ros2)
target_link_libraries(crossgait_ros2 PUBLIC crossgait::crossgait crossgait_node_status
                      PRIVATE crossgait_ros2_msgs CycloneDDS::ddsc)
target_compile_options(crossgait_ros2 PRIVATE $<$<COMPILE_LANGUAGE:CXX>:${CROSSGAIT_WARNINGS}>)
# No shared precompiled header: idlc's generated C source compiles into this target too.

add_executable(crossgait_cli
  crossgait/cli/main.cpp
  crossgait/cli/common.cpp
  crossgait/cli/info_command.cpp
  crossgait/cli/model_command.cpp
  crossgait/cli/mae_command.cpp
  crossgait/cli/data_command.cpp
  crossgait/cli/train_command.cpp
  crossgait/cli/plot_command.cpp
  crossgait/cli/sim_command.cpp
  crossgait/cli/eval_scenarios_command.cpp
  crossgait/cli/eval_command.cpp
  crossgait/cli/node_command.cpp
  crossgait/cli/bench_command.cpp
  # The runtime benchmark belongs to the tool, not the library (it runs python3).
  bench/runtime_bench.cpp
)
set_target_properties(crossgait_cli PROPERTIES OUTPUT_NAME crossgait RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/bin")
target_link_libraries(crossgait_cli PRIVATE crossgait::crossgait crossgait::sim crossgait::eval crossgait::ros crossgait::ros2 CLI11::CLI11)
target_compile_options(crossgait_cli PRIVATE ${CROSSGAIT_WARNINGS})
target_precompile_headers(crossgait_cli REUSE_FROM crossgait)
set_source_files_properties(crossgait/cli/sim_command.cpp crossgait/cli/eval_scenarios_command.cpp
  crossgait/cli/eval_command.cpp
  crossgait/cli/bench_command.cpp
  PROPERTIES SKIP_PRECOMPILE_HEADERS ON)

if(CROSSGAIT_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_executable(crossgait_tests
    crossgait/config/config_test.cpp
    crossgait/config/methods_test.cpp
    crossgait/gait/dynamic_window_test.cpp
    crossgait/testing/test_support.cpp
    crossgait/checkpoint/state_dict_io_test.cpp
    crossgait/models/vit_mae_test.cpp
    crossgait/models/causal_cnn_test.cpp
    crossgait/models/fusion_test.cpp
    crossgait/models/losses_test.cpp
    crossgait/data/image_preprocess_test.cpp
    crossgait/data/manifest_test.cpp
    crossgait/data/csv_recording_test.cpp
    crossgait/data/synchroniser_test.cpp
    crossgait/data/mcap_reader_test.cpp
    crossgait/data/mcap_writer_test.cpp
    crossgait/data/ros2_messages_test.cpp
    crossgait/data/ros1_bag_test.cpp
    crossgait/data/importer_test.cpp
    crossgait/data/dataset_test.cpp
    crossgait/data/recording_test.cpp
    crossgait/gait/gait_cost_test.cpp
    crossgait/util/npy_test.cpp
    crossgait/util/atomic_file_test.cpp
    crossgait/util/check_test.cpp
    crossgait/util/heap_reuse_test.cpp
    crossgait/cli/cli_test.cpp
    crossgait/util/line_plot_test.cpp
    crossgait/train/metrics_log_test.cpp
    crossgait/train/training_plot_test.cpp
    crossgait/testing/test_fixture.cpp
    crossgait/train/trainer_test.cpp
    crossgait/train/distributed_test.cpp
    crossgait/train/training_data_test.cpp
    crossgait/bundle/model_bundle_test.cpp
    crossgait/eval/metrics_test.cpp
    crossgait/eval/confusion_plot_test.cpp
    crossgait/eval/svc_test.cpp
    crossgait/eval/window_features_test.cpp
    crossgait/eval/embedding_eval_test.cpp
    crossgait/eval/embedding_report_test.cpp
    crossgait/runtime/engine_test.cpp
    crossgait/runtime/proprioception_buffer_test.cpp
    crossgait/runtime/caching_allocator_test.cpp
    crossgait/testing/test_bundle.cpp
    crossgait/runtime/vision_inference_test.cpp
    crossgait/runtime/tick_network_test.cpp
    # Interposes malloc in the test binary (counts allocations in the engine's tick).
    crossgait/testing/malloc_counter.cpp
    crossgait/sim/robot_test.cpp
    crossgait/sim/terrain_test.cpp
    crossgait/sim/gait_controller_test.cpp
    crossgait/sim/simulator_test.cpp
    crossgait/sim/world_builder_test.cpp
    crossgait/sim/gait_source_test.cpp
    crossgait/sim/scenario_test.cpp
    crossgait/sim/collect_test.cpp
    crossgait/eval/scenario_eval_test.cpp
    crossgait/eval/engine_gait_source_test.cpp
    crossgait/ros/node_test.cpp
    crossgait/ros/ros2_node_test.cpp
    crossgait/ros/ros2_replay_test.cpp
    crossgait/testing/tick_replay.cpp
  )
  set_source_files_properties(crossgait/sim/robot_test.cpp crossgait/sim/terrain_test.cpp
    crossgait/sim/gait_controller_test.cpp crossgait/sim/simulator_test.cpp crossgait/sim/world_builder_test.cpp
    crossgait/sim/gait_source_test.cpp crossgait/sim/scenario_test.cpp crossgait/sim/collect_test.cpp crossgait/testing/test_fixture.cpp crossgait/config/methods_test.cpp
    crossgait/eval/confusion_plot_test.cpp crossgait/testing/malloc_counter.cpp
    PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
  # eProsima Fast DDS (Debian libfastrtps-dev): the ROS 2 node test's independent participant.
  find_package(fastrtps REQUIRED)
  # MuJoCo itself: the world builder's test checks its meshes against MuJoCo's own box placement
  # (linked only: its header is in /usr/include, and its qhull include folder would change every
  # test file's flags).
  target_link_libraries(crossgait_tests PRIVATE crossgait::crossgait crossgait::sim crossgait::eval crossgait::ros
                        crossgait::ros2 fastrtps fastcdr $<LINK_ONLY:mujoco::mujoco> GTest::gtest GTest::gtest_main)
  target_compile_options(crossgait_tests PRIVATE ${CROSSGAIT_WARNINGS})
  target_compile_definitions(crossgait_tests PRIVATE
    CROSSGAIT_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
    CROSSGAIT_PYTHON="${CROSSGAIT_PYTHON}"
    CROSSGAIT_CLI="$<TARGET_FILE:crossgait_cli>")
  target_precompile_headers(crossgait_tests REUSE_FROM crossgait)
  add_dependencies(crossgait_tests crossgait_cli)
  include(GoogleTest)
  gtest_discover_tests(crossgait_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endif()

if(CROSSGAIT_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_executable(crossgait_bench_modules bench/modules_bench.cpp)
  target_link_libraries(crossgait_bench_modules PRIVATE crossgait::crossgait benchmark::benchmark)
  target_compile_options(crossgait_bench_modules PRIVATE ${CROSSGAIT_WARNINGS})
  target_precompile_headers(crossgait_bench_modules REUSE_FROM crossgait)
  add_executable(crossgait_bench_import bench/import_bench.cpp)
  target_link_libraries(crossgait_bench_import PRIVATE crossgait::crossgait)
  target_compile_options(crossgait_bench_import PRIVATE ${CROSSGAIT_WARNINGS})
  set_source_files_properties(bench/import_bench.cpp PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
  add_executable(crossgait_bench_train bench/train_bench.cpp)
  target_link_libraries(crossgait_bench_train PRIVATE crossgait::crossgait)
  target_compile_options(crossgait_bench_train PRIVATE ${CROSSGAIT_WARNINGS})
  target_precompile_headers(crossgait_bench_train REUSE_FROM crossgait)
  # The runtime's soak (docs/reliability.md): a program that runs for minutes, not a benchmark.
  add_executable(crossgait_soak_runtime bench/runtime_soak.cpp)
  target_link_libraries(crossgait_soak_runtime PRIVATE crossgait::crossgait)
  target_compile_options(crossgait_soak_runtime PRIVATE ${CROSSGAIT_WARNINGS})
  target_precompile_headers(crossgait_soak_runtime REUSE_FROM crossgait)
  # The same soak through the ROS 1 node over loopback: runs roscore and the tool.
  add_executable(crossgait_soak_node bench/node_soak.cpp)
  target_link_libraries(crossgait_soak_node PRIVATE crossgait::crossgait crossgait::ros)
  target_compile_options(crossgait_soak_node PRIVATE ${CROSSGAIT_WARNINGS})
  target_compile_definitions(crossgait_soak_node PRIVATE CROSSGAIT_CLI="$<TARGET_FILE:crossgait_cli>")
  add_dependencies(crossgait_soak_node crossgait_cli)
  set_source_files_properties(bench/node_soak.cpp PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
  set_target_properties(crossgait_bench_modules crossgait_bench_import crossgait_bench_train crossgait_soak_runtime crossgait_soak_node PROPERTIES
    RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/bin")
endif()
