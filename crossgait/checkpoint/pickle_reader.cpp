#include "crossgait/checkpoint/pickle_reader.h"

#include <caffe2/serialize/inline_container.h>

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <new>
#include <sstream>

namespace crossgait::checkpoint {

// Written without C++20's <bit>: the fuzz build compiles this file as C++17 (clang 14 cannot
// compile LibTorch 1.13's headers as C++20 against libstdc++ 12).
static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
              "torch.save archives are little-endian; this reader copies their bytes as they are");

namespace {

template <class... F>
struct Overloaded : F... {
  using F::operator()...;
};
template <class... F>
Overloaded(F...) -> Overloaded<F...>;

// Pickle opcodes (CPython Lib/pickle.py), grouped by the protocol that introduced them.
enum Op : uint8_t {
  kMark = '(',
  kStop = '.',
  kPop = '0',
  kPopMark = '1',
  kDup = '2',
  kFloat = 'F',
  kInt = 'I',
  kBinInt = 'J',
  kBinInt1 = 'K',
  kLong = 'L',
  kBinInt2 = 'M',
  kNone = 'N',
  kPersId = 'P',
  kBinPersId = 'Q',
  kReduce = 'R',
  kString = 'S',
  kBinString = 'T',
  kShortBinString = 'U',
  kUnicode = 'V',
  kBinUnicode = 'X',
  kAppend = 'a',
  kBuild = 'b',
  kGlobal = 'c',
  kDict = 'd',
  kEmptyDict = '}',
  kAppends = 'e',
  kGet = 'g',
  kBinGet = 'h',
  kInst = 'i',
  kLongBinGet = 'j',
  kList = 'l',
  kEmptyList = ']',
  kObj = 'o',
  kPut = 'p',
  kBinPut = 'q',
  kLongBinPut = 'r',
  kSetItem = 's',
  kTuple = 't',
  kEmptyTuple = ')',
  kSetItems = 'u',
  kBinFloat = 'G',
  // Protocol 2.
  kProto = 0x80,
  kNewObj = 0x81,
  kExt1 = 0x82,
  kExt2 = 0x83,
  kExt4 = 0x84,
  kTuple1 = 0x85,
  kTuple2 = 0x86,
  kTuple3 = 0x87,
  kNewTrue = 0x88,
  kNewFalse = 0x89,
  kLong1 = 0x8a,
  kLong4 = 0x8b,
  // Protocol 3.
  kBinBytes = 'B',
  kShortBinBytes = 'C',
  // Protocol 4.
  kShortBinUnicode = 0x8c,
  kBinUnicode8 = 0x8d,
  kBinBytes8 = 0x8e,
  kEmptySet = 0x8f,
  kAddItems = 0x90,
  kFrozenSet = 0x91,
  kNewObjEx = 0x92,
  kStackGlobal = 0x93,
  kMemoize = 0x94,
  kFrame = 0x95,
  // Protocol 5.
  kByteArray8 = 0x96,
  kNextBuffer = 0x97,
  kReadonlyBuffer = 0x98,
};

constexpr int kMaxProtocol = 5;
constexpr int kMaxReprDepth = 64;
constexpr int kMaxKeyDepth = 32;

[[noreturn]] void fail(const std::string& message) { throw PickleError(message); }

// The bits of a double and back (std::bit_cast without C++20).
uint64_t double_bits(double d) {
  uint64_t bits = 0;
  std::memcpy(&bits, &d, sizeof bits);
  return bits;
}
double double_from_bits(uint64_t bits) {
  double d = 0;
  std::memcpy(&d, &bits, sizeof d);
  return d;
}

std::string with_article(const std::string& noun) {
  bool vowel =
      !noun.empty() && std::string_view("aeiouAEIOU").find(noun[0]) != std::string_view::npos;
  return (vowel ? "an " : "a ") + noun;
}

std::string hex_byte(uint8_t b) {
  static constexpr char kDigits[] = "0123456789abcdef";
  return std::string("0x") + kDigits[b >> 4] + kDigits[b & 15];
}

// Python's hash equality for keys, as a string: equal keys give equal signatures.
std::string key_signature(const PickleValuePtr& key, int depth = 0) {
  if (!key) return "n";
  auto by_identity = [&] { return "p" + std::to_string(reinterpret_cast<uintptr_t>(key.get())); };
  return std::visit(Overloaded{
                        [](const PickleNone&) -> std::string { return "n"; },
                        [](bool b) -> std::string { return b ? "i1" : "i0"; },
                        [](int64_t i) -> std::string { return "i" + std::to_string(i); },
                        [](double d) -> std::string {
                          // 2.0 == 2 in Python, so integral floats share the int signature.
                          if (std::isfinite(d) && d == std::trunc(d) && std::fabs(d) < 9.0e18) {
                            return "i" + std::to_string(static_cast<int64_t>(d));
                          }
                          return "f" + std::to_string(double_bits(d));
                        },
                        [](const std::string& s) -> std::string { return "s" + s; },
                        [](const PickleBytes& b) -> std::string { return "b" + b.data; },
                        [](const PickleGlobal& g) -> std::string { return "g" + g.full_name(); },
                        [&](const PickleTuple& t) -> std::string {
                          if (depth > kMaxKeyDepth) return by_identity();
                          std::string sig = "t" + std::to_string(t.items.size()) + ":";
                          for (const auto& item : t.items) {
                            std::string part = key_signature(item, depth + 1);
                            sig += std::to_string(part.size()) + ":" + part;
                          }
                          return sig;
                        },
                        [&](const auto&) -> std::string { return by_identity(); },
                    },
                    key->value);
}

// Bytes pickled by protocol 2 arrive as _codecs.encode(str, 'latin1'): undo the UTF-8.
std::string utf8_to_latin1(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  for (size_t i = 0; i < s.size();) {
    auto c = static_cast<uint8_t>(s[i]);
    if (c < 0x80) {
      out += static_cast<char>(c);
      i += 1;
    } else if ((c & 0xe0) == 0xc0 && i + 1 < s.size() &&
               (static_cast<uint8_t>(s[i + 1]) & 0xc0) == 0x80) {
      uint32_t cp = ((c & 0x1fu) << 6) | (static_cast<uint8_t>(s[i + 1]) & 0x3fu);
      if (cp > 0xff) fail("_codecs.encode(..., 'latin1') of a character above U+00FF");
      out += static_cast<char>(cp);
      i += 2;
    } else {
      fail("_codecs.encode(..., 'latin1') of text that is not latin-1");
    }
  }
  return out;
}

int64_t as_int(const PickleValuePtr& v, const char* what) {
  if (!v) fail(std::string(what) + " is missing");
  if (const auto* i = std::get_if<int64_t>(&v->value)) return *i;
  if (const auto* b = std::get_if<bool>(&v->value)) return *b ? 1 : 0;
  fail(std::string(what) + " is " + v->described() + ", not an int");
}

const std::string& as_str(const PickleValuePtr& v, const char* what) {
  if (!v || !v->is<std::string>()) {
    fail(std::string(what) + " is " + (v ? v->described() : "null") + ", not a str");
  }
  return v->as<std::string>();
}

std::vector<int64_t> as_int_vector(const PickleValuePtr& v, const char* what) {
  const std::vector<PickleValuePtr>* items = nullptr;
  if (v && v->is<PickleTuple>()) items = &v->as<PickleTuple>().items;
  if (v && v->is<PickleList>()) items = &v->as<PickleList>().items;
  if (items == nullptr) {
    fail(std::string(what) + " is " + (v ? v->described() : "null") + ", not a tuple of ints");
  }
  std::vector<int64_t> out;
  out.reserve(items->size());
  for (const auto& item : *items) out.push_back(as_int(item, what));
  return out;
}

std::string shape_string(const std::vector<int64_t>& v) {
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + std::to_string(v[i]);
  return s + "]";
}

// torch._utils._rebuild_tensor(_v2)(storage, storage_offset, size, stride, ...): a view of the
// storage, after checking that every element it can reach lies inside the storage.
torch::Tensor rebuild_tensor(const std::vector<PickleValuePtr>& args, const std::string& fn) {
  if (args.size() < 4) fail(fn + " takes at least 4 arguments, got " + std::to_string(args.size()));
  if (!args[0] || !args[0]->is<PickleStorage>()) {
    fail(fn + ": argument 1 is " + (args[0] ? args[0]->described() : "null") + ", not a storage");
  }
  const torch::Tensor& storage = args[0]->as<PickleStorage>().data;
  int64_t offset = as_int(args[1], "storage offset");
  std::vector<int64_t> sizes = as_int_vector(args[2], "tensor size");
  std::vector<int64_t> strides = as_int_vector(args[3], "tensor stride");
  if (sizes.size() != strides.size()) {
    fail(fn + ": size " + shape_string(sizes) + " and stride " + shape_string(strides) +
         " differ in length");
  }
  if (offset < 0) fail(fn + ": negative storage offset " + std::to_string(offset));
  int64_t numel = 1;
  int64_t last = offset;  // highest element index the view reaches
  for (size_t d = 0; d < sizes.size(); ++d) {
    if (sizes[d] < 0 || strides[d] < 0) {
      fail(fn + ": negative size or stride in size " + shape_string(sizes) + ", stride " +
           shape_string(strides));
    }
    int64_t reach = 0;
    if (__builtin_mul_overflow(numel, sizes[d], &numel) ||
        (sizes[d] > 0 && (__builtin_mul_overflow(sizes[d] - 1, strides[d], &reach) ||
                          __builtin_add_overflow(last, reach, &last)))) {
      fail(fn + ": size " + shape_string(sizes) + " with stride " + shape_string(strides) +
           " overflows");
    }
  }
  const int64_t storage_numel = storage.numel();
  if ((numel == 0 && offset > storage_numel) || (numel > 0 && last >= storage_numel)) {
    fail(fn + ": a tensor of size " + shape_string(sizes) + ", stride " + shape_string(strides) +
         " at offset " + std::to_string(offset) + " does not fit in its storage of " +
         std::to_string(storage_numel) + " elements");
  }
  return storage.as_strided(sizes, strides, offset);
}

std::shared_ptr<PickleValue> dict_from_pairs(const PickleValuePtr& source, std::string class_name) {
  PickleDict dict;
  dict.class_name = std::move(class_name);
  if (source) {
    if (source->is<PickleDict>()) {
      for (const auto& [k, v] : source->as<PickleDict>().items()) dict.set(k, v);
    } else {
      const std::vector<PickleValuePtr>* pairs = nullptr;
      if (source->is<PickleList>()) pairs = &source->as<PickleList>().items;
      if (source->is<PickleTuple>()) pairs = &source->as<PickleTuple>().items;
      if (pairs == nullptr) fail(dict.class_name + "() of " + source->described());
      for (const auto& pair : *pairs) {
        if (!pair || !pair->is<PickleTuple>() || pair->as<PickleTuple>().items.size() != 2) {
          fail(dict.class_name + "() of a sequence that is not of (key, value) pairs");
        }
        dict.set(pair->as<PickleTuple>().items[0], pair->as<PickleTuple>().items[1]);
      }
    }
  }
  return make_pickle_value(std::move(dict));
}

bool is_dict_class(const std::string& name) {
  return name == "collections.OrderedDict" || name == "builtins.dict" ||
         name == "collections.defaultdict";
}

std::string normalized_module(std::string module) {
  // Protocol 2 pickles spell Python 3's builtins module the Python 2 way.
  constexpr std::string_view kPython2Builtins = "__builtin__";
  if (std::string_view(module) == kPython2Builtins) module.assign("builtins");
  return module;
}

// REDUCE: calls the few callables whose result we model; anything else becomes an opaque object.
PickleValuePtr call(const PickleValuePtr& callable, const PickleValuePtr& args_value,
                    int depth = 0) {
  if (!args_value || !args_value->is<PickleTuple>()) {
    fail("REDUCE arguments are " + (args_value ? args_value->described() : "null") +
         ", not a tuple");
  }
  const auto& args = args_value->as<PickleTuple>().items;
  if (!callable || !callable->is<PickleGlobal>()) {
    // E.g. a bound method pickled by reference: keep what we know.
    return make_pickle_value(
        PickleObject{"<call of " + (callable ? pickle_repr(*callable, 60) : "null") + ">",
                     args_value,
                     nullptr,
                     {},
                     {}});
  }
  const std::string name = callable->as<PickleGlobal>().full_name();
  if (is_dict_class(name)) {
    // defaultdict's first argument is its default factory, not items.
    bool has_items = name != "collections.defaultdict" && !args.empty();
    return dict_from_pairs(has_items ? args[0] : nullptr, name == "builtins.dict" ? "" : name);
  }
  if (name == "builtins.set" || name == "builtins.frozenset") {
    PickleList list;
    if (!args.empty()) {
      if (args[0]->is<PickleList>()) list.items = args[0]->as<PickleList>().items;
      if (args[0]->is<PickleTuple>()) list.items = args[0]->as<PickleTuple>().items;
    }
    return make_pickle_value(std::move(list));
  }
  if (name == "_codecs.encode" && args.size() == 2 && args[0]->is<std::string>() &&
      args[1]->is<std::string>()) {
    const auto& encoding = args[1]->as<std::string>();
    if (encoding == "latin1" || encoding == "latin-1") {
      return make_pickle_value(PickleBytes{utf8_to_latin1(args[0]->as<std::string>())});
    }
    if (encoding == "utf-8" || encoding == "utf8") {
      return make_pickle_value(PickleBytes{args[0]->as<std::string>()});
    }
  }
  if (name == "torch._utils._rebuild_tensor_v2" || name == "torch._utils._rebuild_tensor") {
    return make_pickle_value(rebuild_tensor(args, name));
  }
  if (name == "torch._utils._rebuild_parameter" ||
      name == "torch._utils._rebuild_parameter_with_state") {
    if (args.empty() || !args[0]->is<torch::Tensor>()) {
      fail(name + ": argument 1 is not a tensor");
    }
    return args[0];
  }
  if (name == "torch._tensor._rebuild_from_type_v2") {
    // (func, new_type, args, state): a tensor subclass; rebuild the plain tensor.
    if (args.size() < 3) fail(name + " takes 4 arguments, got " + std::to_string(args.size()));
    if (depth > 8) fail(name + " nested too deeply");
    return call(args[0], args[2], depth + 1);
  }
  return make_pickle_value(PickleObject{name, args_value, nullptr, {}, {}});
}

class Machine {
 public:
  Machine(std::string_view data, const PersistentLoader& loader) : data_(data), loader_(loader) {}

  PickleValuePtr run() {
    try {
      while (true) {
        op_pos_ = pos_;
        if (pos_ >= data_.size()) fail("truncated pickle: it ends without a STOP opcode");
        op_ = u8();
        if (op_ == kStop) return pop();
        step();
      }
    } catch (const PickleError& e) {
      throw PickleError(std::string("pickle: ") + e.what() + where());
    } catch (const c10::Error& e) {
      throw PickleError(std::string("pickle: ") + e.what_without_backtrace() + where());
    } catch (const std::bad_alloc&) {
      throw PickleError("pickle: out of memory" + where());
    }
  }

 private:
  std::string where() const {
    return " (opcode " + hex_byte(op_) + " at byte " + std::to_string(op_pos_) + ")";
  }

  // --- input ---
  uint8_t u8() {
    if (pos_ >= data_.size()) fail("truncated pickle");
    return static_cast<uint8_t>(data_[pos_++]);
  }
  std::string_view bytes(uint64_t n) {
    if (n > data_.size() - pos_) {
      fail("truncated pickle: needs " + std::to_string(n) + " bytes, " +
           std::to_string(data_.size() - pos_) + " left");
    }
    auto out = data_.substr(pos_, n);
    pos_ += n;
    return out;
  }
  uint64_t le(int n) {
    auto b = bytes(n);
    uint64_t v = 0;
    for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<uint8_t>(b[i]);
    return v;
  }
  std::string_view line() {
    size_t end = data_.find('\n', pos_);
    if (end == std::string_view::npos) fail("truncated pickle: unterminated text argument");
    auto out = data_.substr(pos_, end - pos_);
    pos_ = end + 1;
    return out;
  }

  // --- stack; MARK hides everything below it, as in CPython's metastack ---
  size_t floor() const { return marks_.empty() ? 0 : marks_.back(); }
  void push(PickleValuePtr v) { stack_.push_back(std::move(v)); }
  PickleValuePtr pop() {
    if (stack_.size() <= floor()) fail("stack underflow");
    auto v = std::move(stack_.back());
    stack_.pop_back();
    return v;
  }
  PickleValuePtr& top() {
    if (stack_.size() <= floor()) fail("stack underflow");
    return stack_.back();
  }
  std::vector<PickleValuePtr> pop_mark() {
    if (marks_.empty()) fail("no MARK to pop to");
    size_t mark = marks_.back();
    marks_.pop_back();
    std::vector<PickleValuePtr> items(std::make_move_iterator(stack_.begin() + mark),
                                      std::make_move_iterator(stack_.end()));
    stack_.resize(mark);
    return items;
  }

  void memo_put(uint64_t index) { memo_[index] = top(); }
  void memo_get(uint64_t index) {
    auto it = memo_.find(index);
    if (it == memo_.end()) fail("memo key " + std::to_string(index) + " was never stored");
    push(it->second);
  }

  static PickleValuePtr parse_int_text(std::string_view text) {
    if (text == "00") return make_pickle_value(false);
    if (text == "01") return make_pickle_value(true);
    if (!text.empty() && text.back() == 'L') text.remove_suffix(1);
    int64_t v = 0;
    auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
    if (ec != std::errc() || end != text.data() + text.size()) {
      fail("bad or too large integer literal '" + std::string(text.substr(0, 40)) + "'");
    }
    return make_pickle_value(v);
  }

  PickleValuePtr decode_long(std::string_view b) {
    if (b.empty()) return make_pickle_value(int64_t{0});
    if (b.size() > 8) {
      return make_pickle_value(PickleObject{
          "builtins.int", make_pickle_value(PickleBytes{std::string(b)}), nullptr, {}, {}});
    }
    uint64_t v = 0;
    for (size_t i = b.size(); i-- > 0;) v = (v << 8) | static_cast<uint8_t>(b[i]);
    if (b.size() < 8 && (static_cast<uint8_t>(b.back()) & 0x80))
      v |= ~uint64_t{0} << (8 * b.size());
    return make_pickle_value(static_cast<int64_t>(v));
  }

  PickleValuePtr tuple_of(std::vector<PickleValuePtr> items) {
    return make_pickle_value(PickleTuple{std::move(items)});
  }

  void set_items(const PickleValuePtr& target, std::vector<PickleValuePtr>& kv) {
    if (kv.size() % 2 != 0) fail("SETITEMS with an odd number of items");
    PickleDict* dict = nullptr;
    if (target->is<PickleDict>()) dict = &target->as<PickleDict>();
    if (target->is<PickleObject>()) dict = &target->as<PickleObject>().dict_items;
    if (dict == nullptr) fail("SETITEM on " + target->described());
    for (size_t i = 0; i < kv.size(); i += 2) dict->set(std::move(kv[i]), std::move(kv[i + 1]));
  }

  void append_items(const PickleValuePtr& target, std::vector<PickleValuePtr>& items) {
    std::vector<PickleValuePtr>* list = nullptr;
    if (target->is<PickleList>()) list = &target->as<PickleList>().items;
    if (target->is<PickleObject>()) list = &target->as<PickleObject>().list_items;
    if (list == nullptr) fail("APPEND on " + target->described());
    for (auto& item : items) list->push_back(std::move(item));
  }

  PickleValuePtr new_object(const PickleValuePtr& cls, PickleValuePtr args) {
    if (!cls->is<PickleGlobal>()) fail("NEWOBJ of " + cls->described() + ", not a class");
    if (!args->is<PickleTuple>()) fail("NEWOBJ arguments are " + args->described());
    std::string name = cls->as<PickleGlobal>().full_name();
    if (is_dict_class(name)) return dict_from_pairs(nullptr, name == "builtins.dict" ? "" : name);
    return make_pickle_value(PickleObject{name, std::move(args), nullptr, {}, {}});
  }

  void build() {
    auto state = pop();
    auto& target = top();
    std::visit(Overloaded{
                   [&](PickleObject& o) { o.state = state; },
                   [&](PickleDict& d) { d.attributes = state; },
                   // Python attributes of tensors and lists are not modelled.
                   [&](torch::Tensor&) {},
                   [&](PickleList&) {},
                   [&](auto&) { fail("BUILD on " + target->described()); },
               },
               target->value);
  }

  PickleValuePtr make_global(std::string module, std::string name) {
    return make_pickle_value(PickleGlobal{normalized_module(std::move(module)), std::move(name)});
  }

  PickleValuePtr persistent(PickleValuePtr pid) {
    if (!loader_) fail("the pickle refers to external data (a persistent id) but none is given");
    auto v = loader_(pid);
    if (!v) fail("the persistent loader returned nothing");
    return v;
  }

  void step() {
    switch (op_) {
      case kProto: {
        int protocol = u8();
        if (protocol > kMaxProtocol)
          fail("unsupported pickle protocol " + std::to_string(protocol));
        break;
      }
      case kFrame:
        le(8);  // frames only group opcodes for buffered reading
        break;
      case kMark:
        marks_.push_back(stack_.size());
        break;
      case kPop:
        pop();
        break;
      case kPopMark:
        pop_mark();
        break;
      case kDup:
        push(top());
        break;

      case kNone:
        push(make_pickle_value(PickleNone{}));
        break;
      case kNewTrue:
        push(make_pickle_value(true));
        break;
      case kNewFalse:
        push(make_pickle_value(false));
        break;
      case kBinInt:
        push(make_pickle_value(
            static_cast<int64_t>(static_cast<int32_t>(static_cast<uint32_t>(le(4))))));
        break;
      case kBinInt1:
        push(make_pickle_value(static_cast<int64_t>(u8())));
        break;
      case kBinInt2:
        push(make_pickle_value(static_cast<int64_t>(le(2))));
        break;
      case kLong1:
        push(decode_long(bytes(u8())));
        break;
      case kLong4: {
        auto n = static_cast<int32_t>(static_cast<uint32_t>(le(4)));
        if (n < 0) fail("negative LONG4 length");
        push(decode_long(bytes(static_cast<uint64_t>(n))));
        break;
      }
      case kInt:
      case kLong:
        push(parse_int_text(line()));
        break;
      case kBinFloat: {
        auto b = bytes(8);
        uint64_t bits = 0;
        for (char c : b) bits = (bits << 8) | static_cast<uint8_t>(c);  // big-endian
        push(make_pickle_value(double_from_bits(bits)));
        break;
      }
      case kFloat: {
        std::string text(line());
        char* end = nullptr;
        double d = std::strtod(text.c_str(), &end);
        if (text.empty() || end != text.c_str() + text.size()) fail("bad float literal");
        push(make_pickle_value(d));
        break;
      }

      case kBinUnicode:
      case kBinString:
        push(make_pickle_value(std::string(bytes(le(4)))));
        break;
      case kShortBinUnicode:
      case kShortBinString:
        push(make_pickle_value(std::string(bytes(u8()))));
        break;
      case kBinUnicode8:
        push(make_pickle_value(std::string(bytes(le(8)))));
        break;
      case kBinBytes:
        push(make_pickle_value(PickleBytes{std::string(bytes(le(4)))}));
        break;
      case kShortBinBytes:
        push(make_pickle_value(PickleBytes{std::string(bytes(u8()))}));
        break;
      case kBinBytes8:
      case kByteArray8:
        push(make_pickle_value(PickleBytes{std::string(bytes(le(8)))}));
        break;

      case kEmptyTuple:
        push(tuple_of({}));
        break;
      case kTuple1: {
        auto a = pop();
        push(tuple_of({std::move(a)}));
        break;
      }
      case kTuple2: {
        auto b = pop();
        auto a = pop();
        push(tuple_of({std::move(a), std::move(b)}));
        break;
      }
      case kTuple3: {
        auto c = pop();
        auto b = pop();
        auto a = pop();
        push(tuple_of({std::move(a), std::move(b), std::move(c)}));
        break;
      }
      case kTuple:
        push(tuple_of(pop_mark()));
        break;
      case kEmptyList:
      case kEmptySet:
        push(make_pickle_value(PickleList{}));
        break;
      case kList:
      case kFrozenSet:
        push(make_pickle_value(PickleList{pop_mark()}));
        break;
      case kEmptyDict:
        push(make_pickle_value(PickleDict{}));
        break;
      case kDict: {
        auto kv = pop_mark();
        auto dict = make_pickle_value(PickleDict{});
        set_items(dict, kv);
        push(std::move(dict));
        break;
      }
      case kAppend: {
        std::vector<PickleValuePtr> items{pop()};
        append_items(top(), items);
        break;
      }
      case kAppends:
      case kAddItems: {
        auto items = pop_mark();
        append_items(top(), items);
        break;
      }
      case kSetItem: {
        auto value = pop();
        auto key = pop();
        std::vector<PickleValuePtr> kv{std::move(key), std::move(value)};
        set_items(top(), kv);
        break;
      }
      case kSetItems: {
        auto kv = pop_mark();
        set_items(top(), kv);
        break;
      }

      case kBinPut:
        memo_put(u8());
        break;
      case kLongBinPut:
        memo_put(le(4));
        break;
      case kMemoize:
        memo_put(memo_.size());
        break;
      case kPut:
        memo_put(static_cast<uint64_t>(as_int(parse_int_text(line()), "PUT index")));
        break;
      case kBinGet:
        memo_get(u8());
        break;
      case kLongBinGet:
        memo_get(le(4));
        break;
      case kGet:
        memo_get(static_cast<uint64_t>(as_int(parse_int_text(line()), "GET index")));
        break;

      case kGlobal: {
        std::string module(line());
        std::string name(line());
        push(make_global(std::move(module), std::move(name)));
        break;
      }
      case kStackGlobal: {
        auto name = pop();
        auto module = pop();
        push(make_global(as_str(module, "STACK_GLOBAL module"), as_str(name, "STACK_GLOBAL name")));
        break;
      }
      case kReduce: {
        auto args = pop();
        auto callable = pop();
        push(call(callable, args));
        break;
      }
      case kNewObj: {
        auto args = pop();
        auto cls = pop();
        push(new_object(cls, std::move(args)));
        break;
      }
      case kNewObjEx: {
        pop();  // keyword arguments
        auto args = pop();
        auto cls = pop();
        push(new_object(cls, std::move(args)));
        break;
      }
      case kBuild:
        build();
        break;
      case kBinPersId:
        push(persistent(pop()));
        break;
      case kPersId:
        push(persistent(make_pickle_value(std::string(line()))));
        break;

      case kString:
      case kUnicode:
      case kInst:
      case kObj:
      case kExt1:
      case kExt2:
      case kExt4:
        fail("unsupported pickle opcode " + hex_byte(op_) + " ('" + static_cast<char>(op_) +
             "'; protocol 0/1 text or extension registry)");
      case kNextBuffer:
      case kReadonlyBuffer:
        fail("out-of-band buffers (pickle protocol 5) are not supported");
      default:
        fail("unknown pickle opcode " + hex_byte(op_));
    }
  }

  std::string_view data_;
  const PersistentLoader& loader_;
  size_t pos_ = 0;
  size_t op_pos_ = 0;
  uint8_t op_ = 0;
  std::vector<PickleValuePtr> stack_;
  std::vector<size_t> marks_;
  std::unordered_map<uint64_t, PickleValuePtr> memo_;
};

void repr_into(const PickleValue& v, std::string& out, size_t max_chars, int depth) {
  if (out.size() > max_chars) return;
  if (depth > kMaxReprDepth) {
    out += "...";
    return;
  }
  auto seq = [&](const std::vector<PickleValuePtr>& items, const char* open, const char* close) {
    out += open;
    for (size_t i = 0; i < items.size() && out.size() <= max_chars; ++i) {
      if (i) out += ", ";
      if (items[i]) repr_into(*items[i], out, max_chars, depth + 1);
    }
    if (std::string_view(open) == "(" && items.size() == 1) out += ",";
    out += close;
  };
  std::visit(
      Overloaded{
          [&](const PickleNone&) { out += "None"; },
          [&](bool b) { out += b ? "True" : "False"; },
          [&](int64_t i) { out += std::to_string(i); },
          [&](double d) {
            char buffer[32];
            auto end = std::to_chars(buffer, buffer + sizeof(buffer), d).ptr;
            out.append(buffer, end);
          },
          [&](const std::string& s) { out += "'" + s.substr(0, max_chars) + "'"; },
          [&](const PickleBytes& b) { out += "b'<" + std::to_string(b.data.size()) + " bytes>'"; },
          [&](const PickleList& l) { seq(l.items, "[", "]"); },
          [&](const PickleTuple& t) { seq(t.items, "(", ")"); },
          [&](const PickleDict& d) {
            if (!d.class_name.empty()) out += d.class_name + "(";
            out += "{";
            bool first = true;
            for (const auto& [k, val] : d.items()) {
              if (out.size() > max_chars) break;
              if (!first) out += ", ";
              first = false;
              if (k) repr_into(*k, out, max_chars, depth + 1);
              out += ": ";
              if (val) repr_into(*val, out, max_chars, depth + 1);
            }
            out += "}";
            if (!d.class_name.empty()) out += ")";
          },
          [&](const torch::Tensor& t) {
            std::ostringstream s;
            s << "tensor(shape " << t.sizes() << ", " << c10::toString(t.scalar_type()) << ")";
            out += s.str();
          },
          [&](const PickleStorage& s) { out += "storage(" + std::to_string(s.data.numel()) + ")"; },
          [&](const PickleGlobal& g) { out += g.full_name(); },
          [&](const PickleObject& o) {
            out += o.class_name + "(";
            if (o.args) repr_into(*o.args, out, max_chars, depth + 1);
            if (o.state) {
              out += ", state=";
              repr_into(*o.state, out, max_chars, depth + 1);
            }
            out += ")";
          },
      },
      v.value);
}

}  // namespace

void PickleDict::set(PickleValuePtr key, PickleValuePtr value) {
  std::string sig = key_signature(key);
  auto [it, inserted] = index_.try_emplace(std::move(sig), items_.size());
  if (inserted) {
    items_.emplace_back(std::move(key), std::move(value));
  } else {
    items_[it->second].second = std::move(value);
  }
}

PickleValuePtr PickleDict::find(std::string_view key) const {
  std::string sig = "s";
  sig += key;
  auto it = index_.find(sig);
  return it == index_.end() ? nullptr : items_[it->second].second;
}

void PickleValue::release_children(std::vector<PickleValuePtr>& out) {
  auto take = [&](std::vector<PickleValuePtr>& v) {
    for (auto& p : v) {
      if (p) out.push_back(std::move(p));
    }
    v.clear();
  };
  auto take_dict = [&](PickleDict& d) {
    for (auto& [k, v] : d.mutable_items()) {
      if (k) out.push_back(std::move(k));
      if (v) out.push_back(std::move(v));
    }
    d.mutable_items().clear();
    if (d.attributes) out.push_back(std::move(d.attributes));
  };
  std::visit(Overloaded{
                 [&](PickleList& l) { take(l.items); },
                 [&](PickleTuple& t) { take(t.items); },
                 [&](PickleDict& d) { take_dict(d); },
                 [&](PickleObject& o) {
                   if (o.args) out.push_back(std::move(o.args));
                   if (o.state) out.push_back(std::move(o.state));
                   take_dict(o.dict_items);
                   take(o.list_items);
                 },
                 [&](auto&) {},
             },
             value);
}

PickleValue::~PickleValue() {
  std::vector<PickleValuePtr> pending;
  release_children(pending);
  while (!pending.empty()) {
    PickleValuePtr v = std::move(pending.back());
    pending.pop_back();
    // Only the last owner dismantles; the value then dies here with no children left.
    if (v.use_count() == 1) v->release_children(pending);
  }
}

std::string PickleValue::described() const {
  if (is<PickleNone>()) return "None";
  return with_article(type_name());
}

void PickleValue::throw_type_error(const char* expected) const {
  throw PickleError("expected " + with_article(expected) + " but found " + described());
}

std::string PickleValue::type_name() const {
  return std::visit(
      Overloaded{
          [](const PickleNone&) -> std::string { return "None"; },
          [](bool) -> std::string { return "bool"; },
          [](int64_t) -> std::string { return "int"; },
          [](double) -> std::string { return "float"; },
          [](const std::string&) -> std::string { return "str"; },
          [](const PickleBytes&) -> std::string { return "bytes"; },
          [](const PickleList&) -> std::string { return "list"; },
          [](const PickleTuple&) -> std::string { return "tuple"; },
          [](const PickleDict& d) -> std::string {
            return d.class_name.empty() ? "dict" : d.class_name;
          },
          [](const torch::Tensor&) -> std::string { return "tensor"; },
          [](const PickleStorage&) -> std::string { return "storage"; },
          [](const PickleGlobal& g) -> std::string { return "global " + g.full_name(); },
          [](const PickleObject& o) -> std::string { return o.class_name + " object"; },
      },
      value);
}

std::string pickle_repr(const PickleValue& value, size_t max_chars) {
  std::string out;
  repr_into(value, out, max_chars, 0);
  if (out.size() > max_chars) out = out.substr(0, max_chars) + "...";
  return out;
}

PickleValuePtr unpickle(std::string_view data, const PersistentLoader& persistent_load) {
  return Machine(data, persistent_load).run();
}

namespace {

struct StorageClass {
  const char* name;
  c10::ScalarType dtype;
};

constexpr StorageClass kStorageClasses[] = {
    {"FloatStorage", c10::ScalarType::Float},
    {"DoubleStorage", c10::ScalarType::Double},
    {"HalfStorage", c10::ScalarType::Half},
    {"BFloat16Storage", c10::ScalarType::BFloat16},
    {"LongStorage", c10::ScalarType::Long},
    {"IntStorage", c10::ScalarType::Int},
    {"ShortStorage", c10::ScalarType::Short},
    {"CharStorage", c10::ScalarType::Char},
    {"ByteStorage", c10::ScalarType::Byte},
    {"BoolStorage", c10::ScalarType::Bool},
    {"ComplexFloatStorage", c10::ScalarType::ComplexFloat},
    {"ComplexDoubleStorage", c10::ScalarType::ComplexDouble},
};

}  // namespace

std::optional<c10::ScalarType> storage_class_dtype(std::string_view class_name) {
  for (const auto& c : kStorageClasses) {
    if (class_name == c.name) return c.dtype;
  }
  // Storages saved on their own (not through a tensor) are untyped byte buffers.
  if (class_name == "UntypedStorage") return c10::ScalarType::Byte;
  return std::nullopt;
}

std::optional<std::string> dtype_storage_class(c10::ScalarType dtype) {
  for (const auto& c : kStorageClasses) {
    if (dtype == c.dtype) return std::string(c.name);
  }
  return std::nullopt;
}

PersistentLoader torch_storage_loader(caffe2::serialize::PyTorchStreamReader& reader, StorageRecords* unread) {
  auto cache = std::make_shared<std::unordered_map<std::string, PickleValuePtr>>();
  return [&reader, cache, unread](const PickleValuePtr& pid) -> PickleValuePtr {
    if (!pid->is<PickleTuple>() || pid->as<PickleTuple>().items.size() < 5) {
      fail("persistent id " + pickle_repr(*pid, 80) +
           " is not ('storage', type, key, location, numel)");
    }
    const auto& id = pid->as<PickleTuple>().items;
    if (as_str(id[0], "persistent id tag") != "storage") {
      fail("persistent id of unknown kind '" + id[0]->as<std::string>() + "'");
    }
    if (!id[1]->is<PickleGlobal>()) fail("storage type is " + id[1]->described());
    const auto& type = id[1]->as<PickleGlobal>();
    auto dtype = type.module == "torch" ? storage_class_dtype(type.name) : std::nullopt;
    if (!dtype) fail("unsupported storage type " + type.full_name());
    const std::string& key = as_str(id[2], "storage key");
    const std::string& location = as_str(id[3], "storage location");
    int64_t numel = as_int(id[4], "storage size");
    if (numel < 0) fail("negative storage size " + std::to_string(numel));

    if (auto it = cache->find(key); it != cache->end()) {
      if (it->second->as<PickleStorage>().data.scalar_type() != *dtype) {
        fail("storage " + key + " is used with two different dtypes");
      }
      return it->second;
    }
    const std::string record = "data/" + key;
    if (!reader.hasRecord(record)) {
      fail("the archive has no record '" + record + "' for storage " + key +
           ": the file is incomplete");
    }
    if (unread) {
      // Its size is checked when it is read (LazyStateDict::load).
      auto tensor = torch::empty({numel}, torch::TensorOptions().dtype(*dtype).device(torch::kMeta));
      unread->emplace(tensor.storage().unsafeGetStorageImpl(), record);
      auto value = make_pickle_value(PickleStorage{std::move(tensor), location});
      cache->emplace(key, value);
      return value;
    }
    auto [data, nbytes] = reader.getRecord(record);
    const auto element_size = static_cast<int64_t>(c10::elementSize(*dtype));
    int64_t needed = 0;
    if (__builtin_mul_overflow(numel, element_size, &needed) ||
        static_cast<uint64_t>(needed) > nbytes) {
      fail("record '" + record + "' holds " + std::to_string(nbytes) + " bytes but storage " + key +
           " of " + std::to_string(numel) + " " + c10::toString(*dtype) + " needs " +
           (needed < 0 ? "more" : std::to_string(needed)) + ": the file is truncated or corrupt");
    }
    // The tensor takes ownership of the record's buffer: no copy.
    c10::Storage storage(c10::Storage::use_byte_size_t(), nbytes, std::move(data), nullptr, false);
    auto tensor =
        torch::empty({0}, torch::TensorOptions().dtype(*dtype)).set_(storage, 0, {numel}, {1});
    auto value = make_pickle_value(PickleStorage{std::move(tensor), location});
    cache->emplace(key, value);
    return value;
  };
}

PickleValuePtr load_torch_archive(caffe2::serialize::PyTorchStreamReader& reader, StorageRecords* unread) {
  if (!reader.hasRecord("data.pkl")) {
    std::string records;
    auto all = reader.getAllRecords();
    for (size_t i = 0; i < all.size() && i < 8; ++i) records += (i ? ", " : "") + all[i];
    throw PickleError(
        "the archive has no data.pkl record, so it was not written by torch.save "
        "(a TorchScript file?); it holds: " +
        records);
  }
  if (reader.hasRecord("byteorder")) {
    auto [data, n] = reader.getRecord("byteorder");
    std::string order(static_cast<const char*>(data.get()), n);
    if (order != "little") throw PickleError("the archive was written on a big-endian machine");
  }
  auto [data, n] = reader.getRecord("data.pkl");
  return unpickle(std::string_view(static_cast<const char*>(data.get()), n),
                  torch_storage_loader(reader, unread));
}

}  // namespace crossgait::checkpoint
