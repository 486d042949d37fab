// For tests and soaks that run other programs (roscore, `crossgait node`, rosbag): a child
// process in its own process group, stopped by its destructor, with its output in a log file;
// a free loopback port (util/loopback_port.h) and a ROS environment on it; a program found on PATH.
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "crossgait/util/loopback_port.h"

namespace crossgait::testing {

// Polls `done` every 50 ms until it holds or `timeout_s` passes; its last answer.
inline bool wait_until(double timeout_s, const std::function<bool()>& done) {
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < until) {
    if (done()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return done();
}

using util::free_loopback_port;  // a TCP port on 127.0.0.1 that nothing listens on now

// Points this process and its children at a ROS master on 127.0.0.1:port, loopback only, with
// ROS's home and logs under `dir`; returns the master's URI.
inline std::string use_loopback_ros_master(int port, const std::filesystem::path& dir) {
  const std::string master = "http://127.0.0.1:" + std::to_string(port);
  ::setenv("ROS_MASTER_URI", master.c_str(), 1);
  ::setenv("ROS_IP", "127.0.0.1", 1);
  ::unsetenv("ROS_HOSTNAME");
  ::setenv("ROS_HOME", (dir / "ros_home").c_str(), 1);
  ::setenv("ROS_LOG_DIR", (dir / "ros_log").c_str(), 1);
  return master;
}

// The program's path on PATH; std::runtime_error naming the package to install if absent.
inline std::filesystem::path find_program(const std::string& program, const std::string& package) {
  const char* path = std::getenv("PATH");
  std::istringstream folders(path ? path : "/usr/bin:/bin");
  for (std::string folder; std::getline(folders, folder, ':');) {
    const auto candidate = std::filesystem::path(folder.empty() ? "." : folder) / program;
    if (::access(candidate.c_str(), X_OK) == 0) return candidate;
  }
  throw std::runtime_error(program + " not found on PATH (install " + package + ")");
}

// A subprocess in its own process group (roscore's rosmaster and rosout included), stopped by
// the destructor: SIGINT, then SIGKILL after a grace period, so nothing outlives a failed run.
class ChildProcess {
 public:
  using Clock = std::chrono::steady_clock;

  ChildProcess(std::vector<std::string> args, const std::filesystem::path& log) : log_(log) {
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    const std::string log_name = log.string();
    pid_ = ::fork();
    if (pid_ == 0) {  // only async-signal-safe calls until exec
      ::setpgid(0, 0);
      const int fd = ::open(log_name.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (fd >= 0) {
        ::dup2(fd, 1);
        ::dup2(fd, 2);
      }
      ::execv(argv[0], argv.data());
      ::_exit(127);
    }
    if (pid_ < 0) throw std::runtime_error("fork failed");
    ::setpgid(pid_, pid_);
  }
  ~ChildProcess() { stop(SIGINT, 5.0); }
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  pid_t pid() const { return pid_; }
  std::string log() const {
    std::ifstream in(log_);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  }

  // The exit status once the process has exited within the timeout (-signal if killed).
  std::optional<int> wait_for(double timeout_s) {
    if (status_) return status_;
    const auto until = Clock::now() + std::chrono::duration<double>(timeout_s);
    while (true) {
      int status = 0;
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        status_ = WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
        ::kill(-pid_, SIGKILL);  // whatever it left behind in its group
        return status_;
      }
      if (Clock::now() >= until) return std::nullopt;  // a timeout of 0 asks without waiting
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }

  std::optional<int> stop(int signal, double grace_s) {
    if (status_ || pid_ <= 0) return status_;
    ::kill(-pid_, signal);
    if (auto s = wait_for(grace_s)) return s;
    ::kill(-pid_, SIGKILL);
    wait_for(5.0);
    return std::nullopt;  // did not stop by itself
  }

  // User + system CPU seconds so far (Linux /proc).
  double cpu_seconds() const {
    std::ifstream in("/proc/" + std::to_string(pid_) + "/stat");
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::istringstream rest(text.substr(text.rfind(')') + 2));
    std::string field;
    double utime = 0, stime = 0;
    for (int i = 3; i <= 15 && rest >> field; ++i) {
      if (i == 14) utime = std::stod(field);
      if (i == 15) stime = std::stod(field);
    }
    return (utime + stime) / static_cast<double>(::sysconf(_SC_CLK_TCK));
  }

 private:
  pid_t pid_ = -1;
  std::filesystem::path log_;
  std::optional<int> status_;
};

}  // namespace crossgait::testing
