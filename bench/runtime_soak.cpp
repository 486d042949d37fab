// The runtime engine's soak: drives it for many ticks (simulated sensor time, as fast as it runs)
// with faults injected at random, and checks on every tick what the robot relies on:
//   - the gait is finite, inside the dynamic window's bounds and within its rate limit;
//   - the health names the fault once its timeout has passed (camera silent, frozen or sending
//     garbage: camera_lost; IMU NaN/Inf bursts, joint states missing a joint, IMU stamps going
//     backwards: proprioception_lost), and is nominal again once the data is good;
//   - resident memory, threads and file descriptors stay flat after the warm-up.
//
//   crossgait_soak_runtime [--ticks N] [--seed S] [--model DIR] [--report-every N]
//
// Without --model it soaks an untrained bundle of the `small` preset (the faults, not the
// weights, are the point). Prints a progress line per --report-every ticks on stderr and the
// summary on stdout; exit status 1 if any check failed.
#include <algorithm>
#include <chrono>
#include <cstdio>

#include "bench/soak_faults.h"
#include "crossgait/bundle/model_bundle.h"
#include "crossgait/runtime/engine.h"

using namespace crossgait;

int main(int argc, char** argv) {
  const soak::Options o = soak::parse_options(argc, argv, "crossgait_soak_runtime", false);
  bundle::ModelBundle model = o.model.empty() ? soak::untrained_small_bundle() : bundle::load_model_bundle(o.model);
  soak::TickChecks checks(model.config.window, model.config.runtime);
  const double dt = 1.0 / model.config.runtime.control_rate_hz;
  soak::FaultySensors sensors(o.seed, soak::joint_names(model), 640, 480);
  runtime::Engine engine(std::move(model));
  soak::ResourceWatch watch;
  const auto wall_start = std::chrono::steady_clock::now();
  const uint64_t warmup = std::min<uint64_t>(o.ticks / 10, 20000);

  for (uint64_t tick = 0; tick < o.ticks; ++tick) {
    sensors.update_fault();
    // The sensors up to this tick.
    sensors.imu([&](const data::ImuSample& s) { engine.on_imu(s); });
    sensors.joints([&](const data::JointStateSample& s) { engine.on_joints(s); });
    sensors.camera([&](const data::CameraFrame& f) {
      engine.on_camera(f);
      // Sensor time runs here many times faster than on the robot; waiting for the encoder
      // keeps its latency (milliseconds, against a 50 ms frame period on the robot) from
      // turning into seconds of sensor time.
      engine.wait_for_vision();
    });

    const auto out = engine.tick(sensors.now());
    checks.check(sensors, out.gait, out.health);
    if (tick == warmup) watch.at_warmup();
    if (tick > warmup && tick % 1000 == 0) watch.sample();
    if ((tick + 1) % o.report_every == 0) {
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
      std::fprintf(stderr, "tick %llu: %.0f s wall, RSS %.1f MiB, non-finite %llu, out of bounds %llu, over rate %llu\n",
                   static_cast<unsigned long long>(tick + 1), wall, soak::resident_mib(),
                   static_cast<unsigned long long>(checks.non_finite), static_cast<unsigned long long>(checks.out_of_bounds),
                   static_cast<unsigned long long>(checks.over_rate));
    }
    sensors.advance(dt);
  }
  engine.wait_for_vision();
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  const auto stats = engine.stats();

  std::printf("soak: %llu ticks (%.0f s of sensor time) in %.0f s wall, seed %u\n",
              static_cast<unsigned long long>(o.ticks), static_cast<double>(o.ticks) * dt, wall, o.seed);
  checks.print();
  std::printf("frames: %llu received, %llu encoded, %llu superseded, %llu frozen, %llu rejected\n",
              static_cast<unsigned long long>(stats.frames_received), static_cast<unsigned long long>(stats.frames_encoded),
              static_cast<unsigned long long>(stats.frames_superseded), static_cast<unsigned long long>(stats.frames_frozen),
              static_cast<unsigned long long>(stats.frames_rejected));
  const auto& p = stats.proprioception;
  std::printf("samples dropped: %llu non-finite, %llu backwards, %llu clock jumps, %llu missing joints\n",
              static_cast<unsigned long long>(p.non_finite), static_cast<unsigned long long>(p.backwards),
              static_cast<unsigned long long>(p.clock_jumps), static_cast<unsigned long long>(p.missing_joints));
  watch.print(warmup);
  const bool ok = checks.outputs_ok() && watch.flat();
  std::printf("%s\n", ok ? "PASS" : "FAIL");
  return ok ? 0 : 1;
}
