// A small Python pickle virtual machine for the data.pkl inside torch.save archives.
//
// LibTorch's own unpickler (torch::pickle_load) only knows the types TorchScript knows: it turns
// a collections.OrderedDict (what state_dict() returns) into None and rejects unknown classes.
// This one keeps every dict as an ordered dict, builds tensors from the archive's storages, and
// keeps unknown objects (argparse.Namespace, numpy scalars, ...) as opaque values, so that the
// extras a training checkpoint carries next to its weights never make loading fail.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <variant>
#include <vector>

namespace caffe2::serialize {
class PyTorchStreamReader;
}  // namespace caffe2::serialize

namespace crossgait::checkpoint {

// Malformed or unsupported pickle data; the message says what and where (byte offset).
class PickleError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class PickleValue;
using PickleValuePtr = std::shared_ptr<PickleValue>;
using PickleItems = std::vector<std::pair<PickleValuePtr, PickleValuePtr>>;

struct PickleNone {};

struct PickleBytes {
  std::string data;
};

struct PickleList {
  std::vector<PickleValuePtr> items;
};

struct PickleTuple {
  std::vector<PickleValuePtr> items;
};

// A dict in insertion order. Keys follow Python equality for str, int, bool, float, None, bytes
// and tuples of those (1 == True == 1.0); other keys (objects, tensors) compare by identity.
class PickleDict {
 public:
  // Inserts, or replaces the value of an equal key in place (as Python does).
  void set(PickleValuePtr key, PickleValuePtr value);
  // The value under a str key, or null.
  PickleValuePtr find(std::string_view key) const;
  const PickleItems& items() const { return items_; }
  PickleItems& mutable_items() { return items_; }
  size_t size() const { return items_.size(); }
  bool empty() const { return items_.empty(); }

  std::string class_name;     // "" for a plain dict, else e.g. "collections.OrderedDict"
  PickleValuePtr attributes;  // BUILD state, e.g. the _metadata that state_dict() attaches

 private:
  PickleItems items_;
  std::unordered_map<std::string, size_t> index_;  // key signature -> position in items_
};

// A class or function reference (GLOBAL / STACK_GLOBAL) before it is called.
struct PickleGlobal {
  std::string module;
  std::string name;
  std::string full_name() const { return module + "." + name; }
};

// An untyped-by-Python, typed-by-us torch storage: a 1-D contiguous tensor of its dtype.
struct PickleStorage {
  torch::Tensor data;
  std::string location;  // as saved, e.g. "cpu" or "cuda:0"; the data is always on the CPU
};

// An instance of a class this reader does not model: what was needed to rebuild it in Python.
struct PickleObject {
  std::string class_name;  // "argparse.Namespace", "numpy.core.multiarray.scalar", ...
  PickleValuePtr args;     // the REDUCE / NEWOBJ arguments (a tuple), or null
  PickleValuePtr state;    // the BUILD state (usually a dict of attributes), or null
  PickleDict dict_items;   // SETITEM(S) on a dict subclass
  std::vector<PickleValuePtr> list_items;  // APPEND(S) on a list subclass
};

class PickleValue {
 public:
  // Python ints beyond int64 become a PickleObject "builtins.int" holding the little-endian
  // two's-complement bytes; sets and frozensets become lists.
  using Variant = std::variant<PickleNone, bool, int64_t, double, std::string, PickleBytes,
                               PickleList, PickleTuple, PickleDict, torch::Tensor, PickleStorage,
                               PickleGlobal, PickleObject>;

  explicit PickleValue(Variant v) : value(std::move(v)) {}
  PickleValue(const PickleValue&) = delete;
  PickleValue& operator=(const PickleValue&) = delete;
  // Tears deep trees down iteratively: a hostile pickle can nest lists a million deep.
  ~PickleValue();

  template <class T>
  bool is() const {
    return std::holds_alternative<T>(value);
  }
  // The alternative T; throws PickleError naming the expected and the actual type.
  template <class T>
  T& as() {
    if (auto* p = std::get_if<T>(&value)) return *p;
    throw_type_error(kind_name<T>());
  }
  template <class T>
  const T& as() const {
    if (auto* p = std::get_if<T>(&value)) return *p;
    throw_type_error(kind_name<T>());
  }

  // Python-ish type name for messages: "int", "str", "collections.OrderedDict", "tensor", ...
  std::string type_name() const;
  // The same with an article, for messages: "an int", "a collections.OrderedDict", "None".
  std::string described() const;

  Variant value;

 private:
  template <class T>
  static const char* kind_name() {
    if constexpr (std::is_same_v<T, PickleNone>) return "None";
    if constexpr (std::is_same_v<T, bool>) return "bool";
    if constexpr (std::is_same_v<T, int64_t>) return "int";
    if constexpr (std::is_same_v<T, double>) return "float";
    if constexpr (std::is_same_v<T, std::string>) return "str";
    if constexpr (std::is_same_v<T, PickleBytes>) return "bytes";
    if constexpr (std::is_same_v<T, PickleList>) return "list";
    if constexpr (std::is_same_v<T, PickleTuple>) return "tuple";
    if constexpr (std::is_same_v<T, PickleDict>) return "dict";
    if constexpr (std::is_same_v<T, torch::Tensor>) return "tensor";
    if constexpr (std::is_same_v<T, PickleStorage>) return "storage";
    if constexpr (std::is_same_v<T, PickleGlobal>) return "global";
    if constexpr (std::is_same_v<T, PickleObject>) return "object";
    return "?";
  }
  [[noreturn]] void throw_type_error(const char* expected) const;
  void release_children(std::vector<PickleValuePtr>& out);
};

template <class T>
PickleValuePtr make_pickle_value(T v) {
  return std::make_shared<PickleValue>(PickleValue::Variant(std::in_place_type<T>, std::move(v)));
}

// A short, Python-like rendering for messages and debugging (truncated to about max_chars).
std::string pickle_repr(const PickleValue& value, size_t max_chars = 200);

// Resolves a persistent id (BINPERSID / PERSID) to a value, e.g. a storage; throws PickleError.
using PersistentLoader = std::function<PickleValuePtr(const PickleValuePtr& pid)>;

// Runs the pickle program in `data` (protocols 0-5, minus the text-only string opcodes and
// out-of-band buffers) and returns the value STOP yields. Calls to
// torch._utils._rebuild_tensor_v2 / _rebuild_parameter build tensors viewing the storages that
// `persistent_load` returns (views of one storage share memory, as in Python); autograd flags
// are not restored. Throws PickleError on any malformed input.
PickleValuePtr unpickle(std::string_view data, const PersistentLoader& persistent_load = {});

// torch storage class names ("FloatStorage", ...) and dtypes, both ways.
std::optional<c10::ScalarType> storage_class_dtype(std::string_view class_name);
std::optional<std::string> dtype_storage_class(c10::ScalarType dtype);

// The archive record (data/<key>) of each storage that was left unread, by storage.
using StorageRecords = std::unordered_map<const c10::StorageImpl*, std::string>;

// The persistent loader of torch.save archives: ids ('storage', torch.<T>Storage, key, location,
// numel) become storages read from the record data/<key> (each record read once, then shared).
// With `unread` set, no record is read: each storage is a meta tensor of its dtype and size (no
// memory) and its record is noted in *unread, so that tensors keep their shapes and views and
// can be read one at a time later (LazyStateDict). The loader refers to `reader` and `unread`,
// which must outlive it.
PersistentLoader torch_storage_loader(caffe2::serialize::PyTorchStreamReader& reader,
                                      StorageRecords* unread = nullptr);

// Unpickles data.pkl of a torch.save zip archive with torch_storage_loader.
PickleValuePtr load_torch_archive(caffe2::serialize::PyTorchStreamReader& reader,
                                  StorageRecords* unread = nullptr);

}  // namespace crossgait::checkpoint
