#include "crossgait/checkpoint/state_dict_io.h"
#include "crossgait/util/atomic_file.h"

#include <caffe2/serialize/inline_container.h>
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <unordered_map>
#include <unordered_set>

namespace crossgait::checkpoint {
namespace {

constexpr size_t kListedNames = 10;
constexpr int kMaxNesting = 64;

std::string quoted_list(const std::vector<std::string>& names) {
  std::string out;
  for (size_t i = 0; i < names.size() && i < kListedNames; ++i) {
    out += (i ? ", '" : "'") + names[i] + "'";
  }
  if (names.size() > kListedNames) {
    out += " (and " + std::to_string(names.size() - kListedNames) + " more)";
  }
  return out;
}

std::string shape_string(torch::IntArrayRef sizes) {
  std::string s = "[";
  for (size_t i = 0; i < sizes.size(); ++i) s += (i ? ", " : "") + std::to_string(sizes[i]);
  return s + "]";
}

std::string key_text(const PickleValuePtr& key) {
  if (key->is<std::string>()) return key->as<std::string>();
  if (key->is<int64_t>()) return std::to_string(key->as<int64_t>());
  return pickle_repr(*key, 60);
}

std::string resave_hint(const std::filesystem::path& file) {
  auto resaved = file.parent_path() / (file.stem().string() + "_zip" + file.extension().string());
  return "re-save it in Python with torch >= 1.6, which writes the zip format: "
         "torch.save(torch.load('" +
         file.string() + "'), '" + resaved.string() + "')";
}

// Everything that is not a zip archive is refused before LibTorch sees it, with advice.
void check_is_zip(const std::filesystem::path& file) {
  std::error_code ec;
  if (!std::filesystem::exists(file, ec)) throw CheckpointError(file.string() + ": no such file");
  if (std::filesystem::is_directory(file, ec)) {
    throw CheckpointError(file.string() + ": is a directory, not a checkpoint file");
  }
  std::ifstream in(file, std::ios::binary);
  if (!in) {
    throw CheckpointError(file.string() + ": cannot open (" + std::strerror(errno) + ")");
  }
  unsigned char head[4] = {};
  in.read(reinterpret_cast<char*>(head), sizeof(head));
  const auto got = in.gcount();
  if (got == 4 && head[0] == 'P' && head[1] == 'K' &&
      ((head[2] == 3 && head[3] == 4) || (head[2] == 5 && head[3] == 6))) {
    return;
  }
  if (got == 0) throw CheckpointError(file.string() + ": the file is empty");
  if (head[0] == 0x80) {
    // torch.save before 1.6 (or _use_new_zipfile_serialization=False): a bare pickle stream.
    throw CheckpointError(file.string() +
                          ": is in PyTorch's legacy (pre-1.6, non-zip) torch.save format, which "
                          "crossgait cannot read; " +
                          resave_hint(file));
  }
  std::ostringstream bytes;
  bytes << std::hex;
  for (std::streamsize i = 0; i < got; ++i) bytes << (i ? " " : "") << static_cast<int>(head[i]);
  throw CheckpointError(file.string() +
                        ": is not a PyTorch checkpoint (a torch.save zip "
                        "archive); it starts with bytes " +
                        bytes.str() + ". If it is an old PyTorch checkpoint, " + resave_hint(file));
}

uint64_t le_bytes(const std::string& b, size_t at, int n) {
  uint64_t v = 0;
  for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<uint8_t>(b[at + static_cast<size_t>(i)]);
  return v;
}

std::string read_at(std::ifstream& in, uint64_t offset, uint64_t n) {
  std::string bytes(n, '\0');
  in.seekg(static_cast<std::streamoff>(offset));
  in.read(bytes.data(), static_cast<std::streamsize>(n));
  if (static_cast<uint64_t>(in.gcount()) != n) bytes.clear();
  return bytes;
}

// LibTorch's archive reader allocates the size the zip's central directory claims for a record
// before it reads a byte of it, so a damaged size asks for gigabytes. The sizes are checked here
// first: a record may not claim more than the file holds (torch.save stores records
// uncompressed; a compressed one may expand at most 1032 times, deflate's limit). What the
// reader itself checks (signatures, offsets) is left to it.
void check_record_sizes(const std::filesystem::path& file) {
  std::error_code ec;
  const uint64_t file_size = std::filesystem::file_size(file, ec);
  if (ec) return;  // the reader says why
  std::ifstream in(file, std::ios::binary);
  auto corrupt = [&](const std::string& what) {
    throw CheckpointError(file.string() + ": the zip archive is corrupt (" + what +
                          "); is the file truncated or damaged? Copy or save it again");
  };
  // The end-of-central-directory record: 22 bytes and a comment of at most 65535.
  const uint64_t tail_size = std::min<uint64_t>(file_size, 22 + 65535 + 20);
  const std::string tail = read_at(in, file_size - tail_size, tail_size);
  if (tail.size() < 22) return;
  size_t eocd = std::string::npos;
  for (size_t i = tail.size() - 22 + 1; i-- > 0;) {
    if (le_bytes(tail, i, 4) == 0x06054b50) {
      eocd = i;
      break;
    }
  }
  if (eocd == std::string::npos) return;  // not found: the reader refuses the file
  uint64_t entries = le_bytes(tail, eocd + 10, 2);
  uint64_t cd_size = le_bytes(tail, eocd + 12, 4);
  uint64_t cd_offset = le_bytes(tail, eocd + 16, 4);
  if ((entries == 0xffff || cd_size == 0xffffffff || cd_offset == 0xffffffff) && eocd >= 20 &&
      le_bytes(tail, eocd - 20, 4) == 0x07064b50) {
    // ZIP64: the locator before the record points at the ZIP64 end of central directory.
    const std::string zip64 = read_at(in, le_bytes(tail, eocd - 20 + 8, 8), 56);
    if (zip64.size() != 56 || le_bytes(zip64, 0, 4) != 0x06064b50) corrupt("a bad ZIP64 end record");
    entries = le_bytes(zip64, 32, 8);
    cd_size = le_bytes(zip64, 40, 8);
    cd_offset = le_bytes(zip64, 48, 8);
  }
  if (cd_size > file_size || cd_offset > file_size - cd_size) {
    corrupt("its central directory of " + std::to_string(cd_size) + " bytes at byte " + std::to_string(cd_offset) +
            " lies outside the file of " + std::to_string(file_size) + " bytes");
  }
  const std::string cd = read_at(in, cd_offset, cd_size);
  if (cd.size() != cd_size) return;
  size_t at = 0;
  for (uint64_t k = 0; k < entries && at + 46 <= cd.size(); ++k) {
    if (le_bytes(cd, at, 4) != 0x02014b50) return;  // the reader reports a bad directory
    const uint64_t method = le_bytes(cd, at + 10, 2);
    uint64_t compressed = le_bytes(cd, at + 20, 4), size = le_bytes(cd, at + 24, 4);
    const size_t name_length = le_bytes(cd, at + 28, 2), extra_length = le_bytes(cd, at + 30, 2);
    const size_t comment_length = le_bytes(cd, at + 32, 2);
    if (at + 46 + name_length + extra_length > cd.size()) return;
    const std::string name = cd.substr(at + 46, name_length);
    // ZIP64 sizes: in the extra field 0x0001, the uncompressed size first, each only if its
    // 32-bit field is 0xffffffff.
    for (size_t e = at + 46 + name_length; e + 4 <= at + 46 + name_length + extra_length;) {
      const uint64_t tag = le_bytes(cd, e, 2), length = le_bytes(cd, e + 2, 2);
      if (tag == 1) {
        size_t field = e + 4;
        if (size == 0xffffffff && field + 8 <= e + 4 + length) {
          size = le_bytes(cd, field, 8);
          field += 8;
        }
        if (compressed == 0xffffffff && field + 8 <= e + 4 + length) compressed = le_bytes(cd, field, 8);
      }
      e += 4 + length;
    }
    const uint64_t limit = method == 0 ? file_size : std::min<uint64_t>(compressed, file_size) * 1032;
    if (size > limit) {
      corrupt("record '" + name + "' claims " + std::to_string(size) + " bytes, more than the " +
              std::to_string(file_size) + "-byte file can hold");
    }
    at += 46 + name_length + extra_length + comment_length;
  }
}

void flatten(const PickleDict& dict, const std::string& prefix, const std::filesystem::path& file,
             const std::string& where, int depth, StateDict& out,
             std::unordered_set<std::string>& seen) {
  if (depth > kMaxNesting) {
    throw CheckpointError(file.string() + ": " + where + " is nested too deeply");
  }
  for (const auto& [key, value] : dict.items()) {
    if (!key->is<std::string>() && !key->is<int64_t>()) {
      throw CheckpointError(file.string() + ": " + where + " has a key " + pickle_repr(*key, 60) +
                            " that is not a string");
    }
    std::string name = prefix.empty() ? key_text(key) : prefix + "." + key_text(key);
    if (value->is<torch::Tensor>()) {
      if (!seen.insert(name).second) {
        throw CheckpointError(file.string() + ": '" + name + "' appears twice in " + where);
      }
      out.emplace_back(name, value->as<torch::Tensor>());
    } else if (value->is<PickleDict>()) {
      flatten(value->as<PickleDict>(), name, file, where, depth + 1, out, seen);
    } else {
      throw CheckpointError(file.string() + ": '" + name + "' in " + where + " is " +
                            value->described() + " (" + pickle_repr(*value, 60) +
                            "), not a tensor");
    }
  }
}

// Protocol 2 pickle of {entry: OrderedDict(name -> tensor)}, the layout torch.save gives.
class PickleWriter {
 public:
  void op(char c) { out_ += c; }
  void str(std::string_view s) {
    op('X');
    u32(static_cast<uint32_t>(s.size()));
    out_ += s;
  }
  void integer(int64_t v) {
    if (v >= 0 && v < 256) {
      op('K');
      out_ += static_cast<char>(v);
    } else if (v >= 0 && v < 65536) {
      op('M');
      out_ += static_cast<char>(v & 0xff);
      out_ += static_cast<char>(v >> 8);
    } else if (v >= std::numeric_limits<int32_t>::min() &&
               v <= std::numeric_limits<int32_t>::max()) {
      op('J');
      u32(static_cast<uint32_t>(static_cast<int32_t>(v)));
    } else {
      op('\x8a');  // LONG1: 8 little-endian two's-complement bytes
      out_ += '\x08';
      auto u = static_cast<uint64_t>(v);
      for (int i = 0; i < 8; ++i) out_ += static_cast<char>((u >> (8 * i)) & 0xff);
    }
  }
  void global(std::string_view module, std::string_view name) {
    op('c');
    out_ += module;
    out_ += '\n';
    out_ += name;
    out_ += '\n';
  }
  void ordered_dict() {
    global("collections", "OrderedDict");
    op(')');  // EMPTY_TUPLE
    op('R');  // REDUCE
  }
  void int_tuple(torch::IntArrayRef values) {
    op('(');
    for (int64_t v : values) integer(v);
    op('t');
  }
  // _rebuild_tensor_v2(storage, 0, size, stride, False, OrderedDict()) of a contiguous tensor.
  void tensor(const torch::Tensor& t, const std::string& storage_class, const std::string& key) {
    global("torch._utils", "_rebuild_tensor_v2");
    op('(');
    op('(');
    str("storage");
    global("torch", storage_class);
    str(key);
    str("cpu");
    integer(t.numel());
    op('t');
    op('Q');  // BINPERSID
    integer(0);
    int_tuple(t.sizes());
    int_tuple(t.strides());
    op('\x89');  // NEWFALSE: requires_grad
    ordered_dict();
    op('t');
    op('R');
  }
  std::string& bytes() { return out_; }

 private:
  void u32(uint32_t v) {
    for (int i = 0; i < 4; ++i) out_ += static_cast<char>((v >> (8 * i)) & 0xff);
  }
  std::string out_;
};

bool valid_utf8(std::string_view s) {
  for (size_t i = 0; i < s.size();) {
    auto c = static_cast<uint8_t>(s[i]);
    size_t n = c < 0x80 ? 1 : (c >> 5) == 6 ? 2 : (c >> 4) == 14 ? 3 : (c >> 3) == 30 ? 4 : 0;
    if (n == 0 || i + n > s.size()) return false;
    for (size_t k = 1; k < n; ++k) {
      if ((static_cast<uint8_t>(s[i + k]) & 0xc0) != 0x80) return false;
    }
    i += n;
  }
  return true;
}

void collect(const torch::nn::Module& module, const std::string& prefix, StateDict& out) {
  for (const auto& p : module.named_parameters(/*recurse=*/false)) {
    if (p.value().defined()) out.emplace_back(prefix + p.key(), p.value());
  }
  for (const auto& b : module.named_buffers(/*recurse=*/false)) {
    if (b.value().defined()) out.emplace_back(prefix + b.key(), b.value());
  }
  for (const auto& child : module.named_children()) {
    collect(*child.value(), prefix + child.key() + ".", out);
  }
}

bool is_float_like(c10::ScalarType t) { return c10::isFloatingType(t) || c10::isComplexType(t); }

// The tensors under `entry` of an unpickled checkpoint, flattened.
StateDict state_dict_of(const PickleValuePtr& root, const std::filesystem::path& file, std::string_view entry) {
  if (!root->is<PickleDict>()) {
    throw CheckpointError(file.string() + ": the top level is " + root->described() +
                          ", not a dict of tensors");
  }
  const PickleDict& top = root->as<PickleDict>();
  const PickleDict* dict = &top;
  std::string where = "the top level";
  if (!entry.empty()) {
    auto value = top.find(entry);
    if (!value) {
      std::vector<std::string> keys;
      size_t tensors = 0;
      for (const auto& [k, v] : top.items()) {
        keys.push_back(key_text(k));
        tensors += v->is<torch::Tensor>() ? 1 : 0;
      }
      std::string hint;
      if (tensors > 0 && 2 * tensors >= top.size()) {
        hint =
            " It looks like a bare state dict (its top-level values are tensors): read it "
            "with an empty entry.";
      }
      throw CheckpointError(file.string() + ": has no '" + std::string(entry) +
                            "' entry; its top-level keys are: " +
                            (keys.empty() ? "(none)" : quoted_list(keys)) + "." + hint);
    }
    where = "'" + std::string(entry) + "'";
    if (!value->is<PickleDict>()) {
      throw CheckpointError(file.string() + ": " + where + " is " + value->described() +
                            ", not a dict of tensors");
    }
    dict = &value->as<PickleDict>();
  }
  StateDict out;
  std::unordered_set<std::string> seen;
  flatten(*dict, "", file, where, 0, out, seen);
  return out;
}

// Runs `read` with LibTorch's and the pickle reader's errors turned into CheckpointError.
template <class Read>
auto reading(const std::filesystem::path& file, Read read) {
  try {
    return read();
  } catch (const PickleError& e) {
    throw CheckpointError(file.string() + ": " + e.what());
  } catch (const c10::Error& e) {
    throw CheckpointError(file.string() +
                          ": cannot read the zip archive (is the file truncated or corrupt?): " +
                          e.what_without_backtrace());
  } catch (const std::bad_alloc&) {
    throw CheckpointError(file.string() + ": out of memory while reading");
  }
}

// A checked archive, its reader still open (for later reads), and its unpickled data.pkl;
// `unread` as load_torch_archive's.
struct OpenArchive {
  std::unique_ptr<caffe2::serialize::PyTorchStreamReader> reader;
  PickleValuePtr root;
};
OpenArchive open_archive(const std::filesystem::path& file, StorageRecords* unread) {
  check_is_zip(file);
  check_record_sizes(file);
  return reading(file, [&] {
    auto reader = std::make_unique<caffe2::serialize::PyTorchStreamReader>(file.string());
    auto root = load_torch_archive(*reader, unread);
    return OpenArchive{std::move(reader), std::move(root)};
  });
}

}  // namespace

PickleValuePtr read_checkpoint(const std::filesystem::path& file) { return open_archive(file, nullptr).root; }

std::vector<std::string> read_checkpoint_keys(const std::filesystem::path& file) {
  auto root = read_checkpoint(file);
  if (!root->is<PickleDict>()) {
    throw CheckpointError(file.string() + ": the top level is " + root->described() +
                          ", not a dict");
  }
  std::vector<std::string> keys;
  for (const auto& [key, value] : root->as<PickleDict>().items()) keys.push_back(key_text(key));
  return keys;
}

StateDict read_state_dict(const std::filesystem::path& file, std::string_view entry) {
  return state_dict_of(read_checkpoint(file), file, entry);
}

struct LazyStateDict::Impl {
  std::filesystem::path file;
  std::unique_ptr<caffe2::serialize::PyTorchStreamReader> reader;
  StorageRecords records;
  PickleValuePtr root;  // holds the meta storages that `records` is keyed by
  StateDict entries;
  std::unordered_map<std::string, size_t> index;
};

LazyStateDict::LazyStateDict(const std::filesystem::path& file, std::string_view entry)
    : impl_(std::make_unique<Impl>()) {
  impl_->file = file;
  auto archive = open_archive(file, &impl_->records);
  impl_->reader = std::move(archive.reader);
  impl_->root = std::move(archive.root);
  impl_->entries = state_dict_of(impl_->root, file, entry);
  for (size_t i = 0; i < impl_->entries.size(); ++i) impl_->index.emplace(impl_->entries[i].first, i);
}

LazyStateDict::~LazyStateDict() = default;

const StateDict& LazyStateDict::entries() const { return impl_->entries; }

const std::filesystem::path& LazyStateDict::file() const { return impl_->file; }

const torch::Tensor* LazyStateDict::find(const std::string& name) const {
  const auto it = impl_->index.find(name);
  return it == impl_->index.end() ? nullptr : &impl_->entries[it->second].second;
}

torch::Tensor LazyStateDict::load(const std::string& name) const {
  const torch::Tensor* meta = find(name);
  if (!meta) throw CheckpointError(impl_->file.string() + ": has no tensor '" + name + "'");
  const auto record = impl_->records.find(meta->storage().unsafeGetStorageImpl());
  TORCH_CHECK(record != impl_->records.end(), "lazy state dict: no record for the storage of ", name);
  return reading(impl_->file, [&] {
    auto [data, nbytes] = impl_->reader->getRecord(record->second);
    const size_t needed = meta->storage().nbytes();
    if (nbytes < needed) {
      throw CheckpointError(impl_->file.string() + ": record '" + record->second + "' holds " +
                            std::to_string(nbytes) + " bytes but '" + name + "' needs " + std::to_string(needed) +
                            ": the file is truncated or corrupt");
    }
    c10::Storage storage(c10::Storage::use_byte_size_t(), nbytes, std::move(data), nullptr, false);
    return torch::empty({0}, torch::TensorOptions().dtype(meta->scalar_type()))
        .set_(storage, meta->storage_offset(), meta->sizes(), meta->strides());
  });
}

void write_state_dict(const std::filesystem::path& file, const StateDict& state_dict,
                      std::string_view entry) {
  // Check everything before creating any file.
  std::unordered_set<std::string> names;
  std::vector<torch::Tensor> contiguous;
  std::vector<std::string> storage_classes;
  for (const auto& entry : state_dict) {
    const std::string& name = entry.first;  // not a structured binding: lambdas capture it in C++17 too
    const torch::Tensor& tensor = entry.second;
    auto fail = [&](const std::string& why) {
      throw CheckpointError(file.string() + ": cannot save '" + name + "': " + why);
    };
    if (!names.insert(name).second) fail("the name appears twice");
    if (!valid_utf8(name)) fail("the name is not valid UTF-8");
    if (!tensor.defined()) fail("the tensor is undefined");
    if (tensor.layout() != torch::kStrided || tensor.is_quantized()) {
      fail("only dense tensors are supported");
    }
    auto storage_class = dtype_storage_class(tensor.scalar_type());
    if (!storage_class) fail(std::string("dtype ") + c10::toString(tensor.scalar_type()));
    storage_classes.push_back(*storage_class);
    contiguous.push_back(tensor.detach().to(torch::kCPU).contiguous());
  }
  if (!valid_utf8(entry)) {
    throw CheckpointError(file.string() + ": the entry name is not valid UTF-8");
  }

  PickleWriter pickle;
  pickle.op('\x80');  // PROTO 2, as torch.save's default
  pickle.op('\x02');
  if (!entry.empty()) {
    pickle.op('}');  // EMPTY_DICT
    pickle.str(entry);
  }
  pickle.ordered_dict();
  pickle.op('(');
  for (size_t i = 0; i < state_dict.size(); ++i) {
    pickle.str(state_dict[i].first);
    pickle.tensor(contiguous[i], storage_classes[i], std::to_string(i));
  }
  pickle.op('u');                      // SETITEMS
  if (!entry.empty()) pickle.op('s');  // SETITEM
  pickle.op('.');

  auto temp = file;
  temp += ".tmp-" + std::to_string(::getpid());
  auto fail = [&](const std::string& why) {
    std::error_code ec;
    std::filesystem::remove(temp, ec);
    throw CheckpointError(file.string() + ": cannot write the checkpoint: " + why);
  };
  try {
    std::ofstream out(temp, std::ios::binary | std::ios::trunc);
    if (!out) fail("cannot create " + temp.string() + " (" + std::strerror(errno) + ")");
    {
      // The writer must finish (writeEndOfFile) before the stream closes.
      // A short write must not reach the writer: it throws, and its destructor then finishes the
      // archive by writing again and throws during the unwinding (std::terminate, a crash on a
      // full disk). The stream's state is checked once the archive is complete instead.
      caffe2::serialize::PyTorchStreamWriter writer([&out](const void* data, size_t n) -> size_t {
        if (out) out.write(static_cast<const char*>(data), static_cast<std::streamsize>(n));
        return n;
      });
      writer.writeRecord("data.pkl", pickle.bytes().data(), pickle.bytes().size());
      writer.writeRecord("byteorder", "little", 6);
      static const char kEmpty = 0;
      for (size_t i = 0; i < contiguous.size(); ++i) {
        const auto& t = contiguous[i];
        const void* data = t.numel() > 0 ? t.data_ptr() : &kEmpty;
        writer.writeRecord("data/" + std::to_string(i), data, t.nbytes());
      }
      writer.writeEndOfFile();
    }
    out.close();
    if (!out) fail("writing " + temp.string() + " failed (" + std::strerror(errno) + "; disk full?)");
    // Synced before the rename, or a crash could leave an empty file under the real name.
    util::commit_file(temp, file);
  } catch (const CheckpointError&) {
    throw;
  } catch (const c10::Error& e) {
    fail(e.what_without_backtrace());
  } catch (const std::exception& e) {
    fail(e.what());
  }
}

StateDict module_state_dict(const torch::nn::Module& module) {
  StateDict out;
  collect(module, "", out);
  return out;
}

void check_loadable(const torch::Tensor& tensor, const std::string& name, torch::IntArrayRef shape,
                    c10::ScalarType dtype, const std::string& source) {
  const std::string key = "'" + name + "'";
  if (!tensor.defined()) {
    throw CheckpointError(source + ": " + key + " is not in the file: the checkpoint was made for another model");
  }
  if (tensor.sizes() != shape) {
    throw CheckpointError(source + ": " + key + " has shape " + shape_string(tensor.sizes()) + " in the file but " +
                          shape_string(shape) +
                          " in the model: the checkpoint was made for another architecture "
                          "(try --preset paper for the public MAE checkpoints)");
  }
  if (is_float_like(tensor.scalar_type()) && !is_float_like(dtype)) {
    throw CheckpointError(source + ": " + key + " is " + c10::toString(tensor.scalar_type()) + " in the file but " +
                          c10::toString(dtype) + " in the model; converting would lose its fractions");
  }
}

LoadReport load_state_dict(torch::nn::Module& module, const StateDict& state_dict,
                           const std::string& source, const LoadOptions& options) {
  const std::string& prefix = options.prefix;
  std::unordered_map<std::string, const torch::Tensor*> file_tensors;
  std::vector<std::string> file_order;
  for (const auto& [name, tensor] : state_dict) {
    if (name.compare(0, prefix.size(), prefix) != 0) continue;
    std::string key = name.substr(prefix.size());
    if (!file_tensors.emplace(key, &tensor).second) {
      throw CheckpointError(source + ": '" + name + "' appears twice");
    }
    file_order.push_back(std::move(key));
  }

  // Validate everything first so that a failed load leaves the module as it was.
  LoadReport report;
  StateDict targets = module_state_dict(module);
  std::unordered_set<std::string> module_names;
  std::vector<std::pair<torch::Tensor, torch::Tensor>> copies;  // (module tensor, file tensor)
  for (const auto& [name, target] : targets) {
    module_names.insert(name);
    auto it = file_tensors.find(name);
    if (it == file_tensors.end()) {
      report.missing.push_back(name);
      continue;
    }
    const torch::Tensor& source_tensor = *it->second;
    if (!source_tensor.defined()) throw CheckpointError(source + ": '" + prefix + name + "' is undefined");
    check_loadable(source_tensor, prefix + name, target.sizes(), target.scalar_type(), source);
    copies.emplace_back(target, source_tensor);
    report.loaded.push_back(name);
  }
  for (const auto& key : file_order) {
    if (module_names.count(key) == 0) report.unexpected.push_back(key);
  }

  if (!options.allow_missing && !report.missing.empty()) {
    std::string message =
        source + ": " + std::to_string(report.missing.size()) + " of the " +
        std::to_string(targets.size()) +
        " tensors of the model are not in the file: " + quoted_list(report.missing);
    if (!prefix.empty()) message += " (looked for keys starting with '" + prefix + "')";
    if (report.loaded.empty() && !state_dict.empty()) {
      std::vector<std::string> names;
      for (const auto& [name, tensor] : state_dict) names.push_back(name);
      message += ". No key matched; the file's keys are like " + quoted_list(names) +
                 " (another model, or a different key prefix?)";
    }
    throw CheckpointError(message);
  }
  if (!options.allow_unexpected && !report.unexpected.empty()) {
    throw CheckpointError(
        source + ": " + std::to_string(report.unexpected.size()) +
        " tensors in the file are not in the model: " + quoted_list(report.unexpected));
  }

  torch::NoGradGuard no_grad;
  for (auto& [target, source_tensor] : copies) {
    target.copy_(source_tensor);  // converts dtype (e.g. float16 -> float32) and device
  }
  return report;
}

}  // namespace crossgait::checkpoint
