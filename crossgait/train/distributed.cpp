#include "crossgait/train/distributed.h"

#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstdlib>
#include <exception>
#include <mutex>
#include <thread>

#include "crossgait/train/training_data.h"

namespace crossgait::train {

namespace {

constexpr size_t kFirstBucketBytes = 1 << 20;   // the first bucket small: its all-reduce starts early
constexpr size_t kBucketBytes = 25 << 20;       // DDP's default cap
constexpr auto kHeartbeatPeriod = std::chrono::milliseconds(500);

const char* const kFix = "Every stage keeps the checkpoint of its last complete epoch: restart the ranks (any number of "
                         "them) with the same command to resume.";

// A whole number from the environment in [lo, hi]; nothing if unset.
std::optional<int> env_int(const char* name, int lo, int hi) {
  const char* text = std::getenv(name);
  if (!text || !*text) return std::nullopt;
  char* end = nullptr;
  const long value = std::strtol(text, &end, 10);
  if (*end != '\0' || value < lo || value > hi) {
    throw TrainingError(std::string(name) + "='" + text + "' is not a whole number in [" + std::to_string(lo) + ", " +
                        std::to_string(hi) + "] (set it as torchrun does, or start the ranks with --nproc N)");
  }
  return static_cast<int>(value);
}

std::string heartbeat_key(int rank) { return "crossgait/heartbeat/" + std::to_string(rank); }
std::string activity_key(int rank) { return "crossgait/activity/" + std::to_string(rank); }

std::string text_of(const std::vector<uint8_t>& bytes) { return {bytes.begin(), bytes.end()}; }

// A c10d or Gloo message's first line (the rest is a C++ stack trace).
std::string first_line(const std::string& message) { return message.substr(0, message.find('\n')); }

bool loopback(const std::string& address) {
  return address == "localhost" || address.rfind("127.", 0) == 0 || address == "::1";
}

}  // namespace

std::optional<RankEnvironment> rank_environment_from_env() {
  const auto world = env_int("WORLD_SIZE", 1, 65536);
  if (!world) return std::nullopt;
  RankEnvironment e;
  e.world_size = *world;
  const auto rank = env_int("RANK", 0, e.world_size - 1);
  if (!rank) throw TrainingError("WORLD_SIZE is set but RANK is not: set RANK in [0, WORLD_SIZE) for every rank");
  e.rank = *rank;
  e.local_rank = env_int("LOCAL_RANK", 0, e.world_size - 1).value_or(e.rank);
  const char* addr = std::getenv("MASTER_ADDR");
  const auto port = env_int("MASTER_PORT", 1, 65535);
  if (!addr || !*addr || !port) {
    throw TrainingError("WORLD_SIZE is set but MASTER_ADDR or MASTER_PORT is not: set both to rank 0's address and a "
                        "free port on it, as torchrun does");
  }
  e.master_addr = addr;
  e.master_port = *port;
  return e;
}

struct DataParallel::Impl {
  RankEnvironment env;
  std::chrono::seconds timeout{300};
  c10::intrusive_ptr<c10d::TCPStore> store, heartbeat_store;  // a connection each: the heartbeat has its own thread
  c10::intrusive_ptr<c10d::ProcessGroupGloo> group;
  std::mutex mutex;  // activity, stop
  std::condition_variable wake;
  std::string activity = "starting";
  bool activity_changed = false, stop = false;
  std::thread heartbeat;

  ~Impl() {  // also when the constructor throws
    {
      std::lock_guard<std::mutex> lock(mutex);
      stop = true;
    }
    wake.notify_all();
    if (heartbeat.joinable()) heartbeat.join();
  }

  c10::intrusive_ptr<c10d::TCPStore> connect(bool server) const {
    c10d::TCPStoreOptions options;
    options.port = static_cast<uint16_t>(env.master_port);
    options.isServer = server;
    options.numWorkers = server ? c10::optional<size_t>(static_cast<size_t>(env.world_size)) : c10::nullopt;
    // The Gloo group's rendezvous waits for every rank (and says which are missing); LibTorch
    // 1.13's server-side wait for the workers sat out its whole timeout even when all had joined.
    options.waitWorkers = false;
    options.timeout = timeout;
    return c10::make_intrusive<c10d::TCPStore>(env.master_addr, options);
  }

  void beat() {
    std::unique_lock<std::mutex> lock(mutex);
    while (!stop) {
      const std::string now = activity;
      lock.unlock();
      try {
        heartbeat_store->add(heartbeat_key(env.rank), 1);
        heartbeat_store->set(activity_key(env.rank), std::vector<uint8_t>(now.begin(), now.end()));
      } catch (const std::exception&) {
        return;  // the store is gone (rank 0 stopped): the next collective reports it
      }
      lock.lock();
      wake.wait_for(lock, kHeartbeatPeriod, [&] { return stop || activity_changed; });
      activity_changed = false;
    }
  }

  // The ranks that never published a heartbeat ("1, 3"), or "" if all did.
  std::string never_started() const {
    std::string missing;
    for (int r = 0; r < env.world_size; ++r) {
      if (!store->check({heartbeat_key(r)})) missing += (missing.empty() ? "" : ", ") + std::to_string(r);
    }
    return missing;
  }

  // Which ranks stopped: those whose heartbeat stood still for four periods.
  std::string who_stopped() const {
    try {
      const auto counts = [&] {
        std::vector<int64_t> c(static_cast<size_t>(env.world_size), -1);
        for (int r = 0; r < env.world_size; ++r) {
          if (store->check({heartbeat_key(r)})) c[static_cast<size_t>(r)] = store->add(heartbeat_key(r), 0);
        }
        return c;
      };
      const auto before = counts();
      std::this_thread::sleep_for(4 * kHeartbeatPeriod);
      const auto after = counts();
      std::string stopped, activities;
      for (int r = 0; r < env.world_size; ++r) {
        const std::string what =
            store->check({activity_key(r)}) ? text_of(store->get(activity_key(r))) : std::string("not started");
        activities += (activities.empty() ? "" : "; ") + std::to_string(r) + ": " + what;
        if (r != env.rank && after[static_cast<size_t>(r)] == before[static_cast<size_t>(r)]) {
          stopped += (stopped.empty() ? "rank " : ", rank ") + std::to_string(r) + " (last: " + what + ")";
        }
      }
      if (stopped.empty()) return "no rank's heartbeat stopped, so one is slow or stuck; the ranks are at: " + activities;
      return stopped + " stopped: it died or froze (its own output says why)";
    } catch (const std::exception&) {
      return env.rank == 0 ? std::string("the rendezvous store failed")
                           : "rank 0 is gone (it holds the rendezvous store at " + env.master_addr + ":" +
                                 std::to_string(env.master_port) + ")";
    }
  }

  [[noreturn]] void fail(const std::string& operation, const std::string& cause) const {
    throw TrainingError("rank " + std::to_string(env.rank) + " of " + std::to_string(env.world_size) + ": " + operation +
                        " failed (" + first_line(cause) + "): " + who_stopped() + ". " + kFix);
  }

  void wait(const c10::intrusive_ptr<c10d::Work>& work, const std::string& operation) const {
    try {
      work->wait(std::chrono::duration_cast<std::chrono::milliseconds>(timeout));
    } catch (const std::exception& e) {
      fail(operation, e.what());
    }
  }
};

DataParallel::DataParallel(const RankEnvironment& environment, std::chrono::seconds timeout)
    : impl_(std::make_unique<Impl>()) {
  Impl& d = *impl_;
  d.env = environment;
  d.timeout = timeout;
  const std::string where = d.env.master_addr + ":" + std::to_string(d.env.master_port);
  try {
    d.store = d.connect(d.env.rank == 0);
    d.heartbeat_store = d.connect(false);
  } catch (const std::exception& e) {
    const std::string cause = first_line(e.what());
    throw TrainingError(
        d.env.rank == 0
            ? "rank 0: cannot hold the rendezvous store at " + where + " (" + cause +
                  "): set MASTER_PORT to a port free on this machine, and MASTER_ADDR to one of its addresses"
            : "rank " + std::to_string(d.env.rank) + ": no rendezvous store at " + where + " within " +
                  std::to_string(timeout.count()) + " s (" + cause + "): start rank 0, and check MASTER_ADDR and MASTER_PORT");
  }
  d.heartbeat_store->add(heartbeat_key(d.env.rank), 1);
  d.heartbeat = std::thread([&d] { d.beat(); });
  try {
    auto options = c10d::ProcessGroupGloo::Options::create(std::chrono::duration_cast<std::chrono::milliseconds>(timeout));
    // Gloo's own sockets: on the loopback interface when the ranks meet there, else on the
    // interface GLOO_SOCKET_IFNAME names, else on the address this host's name resolves to.
    if (const char* interface = std::getenv("GLOO_SOCKET_IFNAME"); interface && *interface) {
      options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(interface));
    } else if (loopback(d.env.master_addr)) {
      options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
    } else {
      options->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    }
    options->threads = 2;
    d.group = c10::make_intrusive<c10d::ProcessGroupGloo>(d.store, d.env.rank, d.env.world_size, options);
  } catch (const std::exception& e) {
    std::string missing;
    try {
      missing = d.never_started();
    } catch (const std::exception&) {
      missing = "";
    }
    if (missing.empty()) d.fail("joining the Gloo process group", e.what());
    const std::string cause = first_line(e.what());
    throw TrainingError("rank " + std::to_string(d.env.rank) + ": not all " + std::to_string(d.env.world_size) +
                        " ranks joined at " + where + " within " + std::to_string(timeout.count()) + " s (" + cause +
                        "): rank(s) " + missing + " never came: start every rank with the same MASTER_ADDR, "
                        "MASTER_PORT and WORLD_SIZE");
  }
}

DataParallel::~DataParallel() = default;

int DataParallel::rank() const { return impl_->env.rank; }
int DataParallel::world_size() const { return impl_->env.world_size; }

void DataParallel::set_activity(const std::string& activity) {
  {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    impl_->activity = activity;
    impl_->activity_changed = true;
  }
  impl_->wake.notify_all();  // the heartbeat publishes it now, off this thread
}

void DataParallel::broadcast(std::vector<torch::Tensor> tensors) {
  if (tensors.empty()) return;
  std::vector<at::Tensor> flat{torch::cat([&] {
    std::vector<torch::Tensor> parts;
    for (const auto& t : tensors) parts.push_back(t.detach().reshape({-1}).to(torch::kFloat64));
    return parts;
  }())};
  impl_->wait(impl_->group->broadcast(flat), "broadcasting rank 0's weights");
  torch::NoGradGuard no_grad;
  int64_t at = 0;
  for (auto& t : tensors) {
    t.detach().copy_(flat[0].narrow(0, at, t.numel()).view(t.sizes()));
    at += t.numel();
  }
}

void DataParallel::all_reduce_sum(torch::Tensor tensor) {
  std::vector<at::Tensor> t{tensor};
  impl_->wait(impl_->group->allreduce(t), "an all-reduce");
}

double DataParallel::average(double value) {
  auto t = torch::full({1}, value, torch::kFloat64);
  all_reduce_sum(t);
  return t.item<double>() / world_size();
}

torch::Tensor DataParallel::all_gather_rows(const torch::Tensor& local) {
  std::vector<at::Tensor> input{local.detach().contiguous()};
  std::vector<std::vector<at::Tensor>> output(1);
  for (int r = 0; r < world_size(); ++r) output[0].push_back(torch::empty_like(input[0]));
  impl_->wait(impl_->group->allgather(output, input), "an all-gather");
  return torch::cat(output[0], 0);
}

void DataParallel::barrier() { impl_->wait(impl_->group->barrier(), "a barrier"); }

// --- gradients -----------------------------------------------------------------------------

struct DataParallel::GradientAverager::State {
  struct Bucket {
    std::vector<size_t> members;  // parameter indices
    torch::Tensor flat;           // their gradients, concatenated
    size_t pending = 0;           // members whose gradient has not arrived this step
    c10::intrusive_ptr<c10d::Work> work;
  };
  DataParallel& group;
  std::vector<torch::Tensor> parameters;
  std::vector<size_t> bucket_of;
  std::vector<int64_t> offset_of;
  std::vector<bool> arrived;
  std::vector<unsigned> hooks;
  std::vector<Bucket> buckets;
  size_t next_launch = 0;
  bool in_backward = false;
  std::exception_ptr launch_error;

  explicit State(DataParallel& g) : group(g) {}

  void launch_ready() {
    while (next_launch < buckets.size() && buckets[next_launch].pending == 0) {
      auto& b = buckets[next_launch++];
      try {
        std::vector<at::Tensor> t{b.flat};
        b.work = group.impl_->group->allreduce(t);
      } catch (...) {
        if (!launch_error) launch_error = std::current_exception();
      }
    }
  }

  void on_gradient(size_t i, const torch::Tensor& gradient) {
    if (!in_backward || arrived[i]) return;
    auto& b = buckets[bucket_of[i]];
    b.flat.narrow(0, offset_of[i], gradient.numel()).copy_(gradient.reshape({-1}));
    arrived[i] = true;
    --b.pending;
    launch_ready();
  }
};

DataParallel::GradientAverager::GradientAverager(DataParallel& group, const std::vector<torch::Tensor>& parameters)
    : state_(std::make_unique<State>(group)) {
  State& s = *state_;
  for (const auto& p : parameters) {
    if (p.requires_grad()) s.parameters.push_back(p);
  }
  s.bucket_of.resize(s.parameters.size());
  s.offset_of.resize(s.parameters.size());
  s.arrived.assign(s.parameters.size(), false);
  size_t cap = kFirstBucketBytes, bytes = 0;
  for (size_t k = s.parameters.size(); k-- > 0;) {  // reverse: roughly the order backward yields gradients
    const auto& p = s.parameters[k];
    TORCH_CHECK(p.scalar_type() == torch::kFloat32 && p.device().is_cpu(),
                "GradientAverager: float32 CPU parameters only");
    const size_t size = static_cast<size_t>(p.numel()) * sizeof(float);
    if (s.buckets.empty() || (bytes > 0 && bytes + size > cap)) {
      if (!s.buckets.empty()) cap = kBucketBytes;
      s.buckets.emplace_back();
      bytes = 0;
    }
    auto& b = s.buckets.back();
    s.bucket_of[k] = s.buckets.size() - 1;
    s.offset_of[k] = static_cast<int64_t>(bytes / sizeof(float));
    b.members.push_back(k);
    bytes += size;
  }
  for (auto& b : s.buckets) {
    int64_t n = 0;
    for (size_t k : b.members) n += s.parameters[k].numel();
    b.flat = torch::zeros({n}, torch::kFloat32);
  }
  State* raw = state_.get();
  for (size_t k = 0; k < s.parameters.size(); ++k) {
    s.hooks.push_back(s.parameters[k].register_hook([raw, k](const torch::Tensor& g) { raw->on_gradient(k, g); }));
  }
}

DataParallel::GradientAverager::~GradientAverager() {
  for (size_t k = 0; k < state_->parameters.size(); ++k) state_->parameters[k].remove_hook(state_->hooks[k]);
}

int64_t DataParallel::GradientAverager::bytes_per_step() const {
  int64_t n = 0;
  for (const auto& b : state_->buckets) n += b.flat.numel() * static_cast<int64_t>(sizeof(float));
  return n;
}

void DataParallel::GradientAverager::backward(const torch::Tensor& loss) {
  State& s = *state_;
  for (auto& b : s.buckets) {
    b.pending = b.members.size();
    b.work.reset();
  }
  std::fill(s.arrived.begin(), s.arrived.end(), false);
  s.next_launch = 0;
  s.launch_error = nullptr;
  s.in_backward = true;
  try {
    loss.backward();
  } catch (...) {
    s.in_backward = false;
    throw;
  }
  s.in_backward = false;
  // Parameters this rank's loss did not reach get a zero share; then the remaining buckets, in
  // order (every rank issues the same collectives in the same order).
  for (auto& b : s.buckets) {
    for (size_t k : b.members) {
      if (!s.arrived[k]) {
        b.flat.narrow(0, s.offset_of[k], s.parameters[k].numel()).zero_();
        s.arrived[k] = true;
        --b.pending;
      }
    }
  }
  s.launch_ready();
  if (s.launch_error) {
    try {
      std::rethrow_exception(s.launch_error);
    } catch (const std::exception& e) {
      s.group.impl_->fail("starting a gradient all-reduce", e.what());
    }
  }
  const double world = s.group.world_size();
  torch::NoGradGuard no_grad;
  for (auto& b : s.buckets) {
    s.group.impl_->wait(b.work, "the gradient all-reduce");
    b.flat.div_(world);
    for (size_t k : b.members) {
      auto& p = s.parameters[k];
      const auto average = b.flat.narrow(0, s.offset_of[k], p.numel()).view(p.sizes());
      if (p.grad().defined()) {
        p.mutable_grad().copy_(average);
      } else {
        p.mutable_grad() = average.clone();
      }
    }
  }
}

}  // namespace crossgait::train
