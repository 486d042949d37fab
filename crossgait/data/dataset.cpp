#include "crossgait/data/dataset.h"

#include "crossgait/data/synchroniser.h"
#include "crossgait/util/atomic_file.h"

#include <H5Cpp.h>
#include <unistd.h>

#include <algorithm>
#include <limits>
#include <map>

namespace crossgait::data {

namespace {

constexpr const char* kFormatName = "crossgait-dataset";
constexpr hsize_t kChunk = 16;  // windows per HDF5 chunk
constexpr size_t kImageBytes = size_t{kDatasetImageSize} * kDatasetImageSize * 3;

H5::StrType vlen_string() { return H5::StrType(H5::PredType::C_S1, H5T_VARIABLE); }

void write_string_attr(H5::H5Object& obj, const std::string& name, const std::string& value) {
  auto type = vlen_string();
  auto attr = obj.createAttribute(name, type, H5::DataSpace(H5S_SCALAR));
  attr.write(type, value);
}

void write_strings_attr(H5::H5Object& obj, const std::string& name,
                        const std::vector<std::string>& values) {
  std::vector<const char*> ptrs;
  for (const auto& v : values) ptrs.push_back(v.c_str());
  hsize_t n = values.size();
  auto attr = obj.createAttribute(name, vlen_string(), H5::DataSpace(1, &n));
  if (n) attr.write(vlen_string(), ptrs.data());
}

template <class T>
void write_scalar_attr(H5::H5Object& obj, const std::string& name, const H5::PredType& type, T value) {
  auto attr = obj.createAttribute(name, type, H5::DataSpace(H5S_SCALAR));
  attr.write(type, &value);
}

std::string read_string_attr(const H5::H5Object& obj, const std::string& name) {
  auto attr = obj.openAttribute(name);
  std::string value;
  attr.read(attr.getStrType(), value);
  return value;
}

std::vector<std::string> read_strings(H5::DataSet ds) {
  auto space = ds.getSpace();
  hsize_t n = 0;
  space.getSimpleExtentDims(&n);
  std::vector<char*> ptrs(n);
  if (n) ds.read(ptrs.data(), vlen_string());
  std::vector<std::string> out(ptrs.begin(), ptrs.end());
  if (n) H5::DataSet::vlenReclaim(ptrs.data(), vlen_string(), space);
  return out;
}

std::vector<std::string> read_strings_attr(const H5::H5Object& obj, const std::string& name) {
  auto attr = obj.openAttribute(name);
  hsize_t n = 0;
  attr.getSpace().getSimpleExtentDims(&n);
  std::vector<char*> ptrs(n);
  if (n) attr.read(vlen_string(), ptrs.data());
  std::vector<std::string> out(ptrs.begin(), ptrs.end());
  for (auto* p : ptrs) free(p);
  return out;
}

void write_strings(H5::Group& g, const std::string& name, const std::vector<std::string>& values) {
  std::vector<const char*> ptrs;
  for (const auto& v : values) ptrs.push_back(v.c_str());
  hsize_t n = values.size();
  auto ds = g.createDataSet(name, vlen_string(), H5::DataSpace(1, &n));
  if (n) ds.write(ptrs.data(), vlen_string());
}

template <class T>
void write_array(H5::Group& g, const std::string& name, const H5::PredType& type,
                 const std::vector<T>& values, std::vector<hsize_t> dims) {
  auto ds = g.createDataSet(name, type, H5::DataSpace(static_cast<int>(dims.size()), dims.data()));
  if (!values.empty()) ds.write(values.data(), type);
}

template <class T>
std::vector<T> read_array(const H5::Group& g, const std::string& name, const H5::PredType& type) {
  auto ds = g.openDataSet(name);
  auto space = ds.getSpace();
  std::vector<T> values(static_cast<size_t>(space.getSimpleExtentNpoints()));
  if (!values.empty()) ds.read(values.data(), type);
  return values;
}

// An extendible [0, dims...] dataset of `type`.
H5::DataSet create_extendible(H5::Group& g, const std::string& name, const H5::PredType& type,
                              const std::vector<hsize_t>& item_dims) {
  std::vector<hsize_t> dims = {0}, max_dims = {H5S_UNLIMITED}, chunk = {kChunk};
  for (auto d : item_dims) {
    dims.push_back(d);
    max_dims.push_back(d);
    chunk.push_back(d);
  }
  H5::DataSpace space(static_cast<int>(dims.size()), dims.data(), max_dims.data());
  H5::DSetCreatPropList props;
  props.setChunk(static_cast<int>(chunk.size()), chunk.data());
  return g.createDataSet(name, type, space, props);
}

// Appends `count` items to an extendible dataset.
void append_rows(H5::DataSet& ds, const H5::PredType& type, const void* data, hsize_t count) {
  if (count == 0) return;
  auto space = ds.getSpace();
  const int rank = space.getSimpleExtentNdims();
  std::vector<hsize_t> dims(static_cast<size_t>(rank));
  space.getSimpleExtentDims(dims.data());
  std::vector<hsize_t> new_dims = dims, offset(static_cast<size_t>(rank), 0), extent = dims;
  new_dims[0] += count;
  ds.extend(new_dims.data());
  offset[0] = dims[0];
  extent[0] = count;
  auto file_space = ds.getSpace();
  file_space.selectHyperslab(H5S_SELECT_SET, extent.data(), offset.data());
  H5::DataSpace memory(rank, extent.data());
  ds.write(data, type, memory, file_space);
}

template <class F>
auto with_file_errors(const std::filesystem::path& file, const std::string& doing, F body) {
  try {
    return body();
  } catch (const H5::Exception& e) {
    throw DatasetError(file.string() + ": HDF5 error while " + doing + ": " + e.getDetailMsg());
  }
}

// The /labels group: one row per (terrain, gait) with raw and normalised terms and the cost.
void write_labels_group(H5::H5File& h5, const gait::LabelTable& table) {
  if (h5.nameExists("/labels")) h5.unlink("/labels");
  auto g = h5.createGroup("/labels");
  std::vector<std::string> terrains;
  std::vector<double> gaits, terms, normalised, cost;
  std::vector<uint8_t> chosen;
  for (const auto& r : table.rows) {
    terrains.push_back(r.terms.terrain);
    gaits.insert(gaits.end(), {r.terms.gait.step_height, r.terms.gait.hip_splay});
    terms.insert(terms.end(), {r.terms.angular_velocity_rms, r.terms.vertical_acceleration_rms,
                               r.terms.joint_effort_rms, static_cast<double>(r.terms.samples)});
    normalised.insert(normalised.end(), {r.w, r.a_z, r.j});
    cost.push_back(r.cost);
    chosen.push_back(r.chosen ? 1 : 0);
  }
  const hsize_t n = table.rows.size();
  write_strings(g, "terrain", terrains);
  write_array(g, "gait", H5::PredType::NATIVE_DOUBLE, gaits, {n, 2});
  write_array(g, "terms", H5::PredType::NATIVE_DOUBLE, terms, {n, 4});
  write_array(g, "normalised", H5::PredType::NATIVE_DOUBLE, normalised, {n, 3});
  write_array(g, "cost", H5::PredType::NATIVE_DOUBLE, cost, {n});
  write_array(g, "chosen", H5::PredType::NATIVE_UINT8, chosen, {n});
  write_array(g, "weights", H5::PredType::NATIVE_DOUBLE,
              std::vector<double>{table.weights.alpha, table.weights.beta, table.weights.gamma}, {3});
  write_string_attr(g, "csv", gait::label_table_csv(table));
  write_string_attr(g, "yaml", gait::label_table_yaml(table));
}

}  // namespace

// ---------------------------------------------------------------------------------- writer ----

struct DatasetWriter::Impl {
  std::filesystem::path file, tmp;
  H5::H5File h5;
  int channels = 0, window = 0;
  bool images = true;
  struct ClassBuffers {
    H5::DataSet time_series, image, gait, stamp, recording;
    std::vector<float> ts, gaits;
    std::vector<uint8_t> images;
    std::vector<double> stamps;
    std::vector<int32_t> recordings;
    int64_t count = 0;
  };
  std::vector<ClassBuffers> classes;
  bool finished = false;

  void flush(ClassBuffers& c) {
    const hsize_t n = c.stamps.size();
    append_rows(c.time_series, H5::PredType::NATIVE_FLOAT, c.ts.data(), n);
    if (images) append_rows(c.image, H5::PredType::NATIVE_UINT8, c.images.data(), n);
    append_rows(c.gait, H5::PredType::NATIVE_FLOAT, c.gaits.data(), n);
    append_rows(c.stamp, H5::PredType::NATIVE_DOUBLE, c.stamps.data(), n);
    append_rows(c.recording, H5::PredType::NATIVE_INT32, c.recordings.data(), n);
    c.ts.clear(), c.images.clear(), c.gaits.clear(), c.stamps.clear(), c.recordings.clear();
  }
};

DatasetWriter::DatasetWriter(const std::filesystem::path& file, std::vector<std::string> classes,
                             std::vector<std::string> channel_names, int window,
                             double sample_rate_hz, const std::string& source_manifest, bool images)
    : impl_(std::make_unique<Impl>()) {
  H5::Exception::dontPrint();
  impl_->file = file;
  impl_->tmp = file;
  impl_->tmp += ".tmp-" + std::to_string(::getpid());
  impl_->channels = static_cast<int>(channel_names.size());
  impl_->window = window;
  impl_->images = images;
  with_file_errors(file, "creating the dataset", [&] {
    impl_->h5 = H5::H5File(impl_->tmp.string(), H5F_ACC_TRUNC);
    auto root = impl_->h5.openGroup("/");
    write_string_attr(root, "format", kFormatName);
    write_scalar_attr(root, "format_version", H5::PredType::NATIVE_INT32, int32_t{kDatasetFormatVersion});
    write_strings_attr(root, "class_names", classes);
    write_strings_attr(root, "channel_names", channel_names);
    write_scalar_attr(root, "sample_rate_hz", H5::PredType::NATIVE_DOUBLE, sample_rate_hz);
    write_string_attr(root, "source_manifest", source_manifest);
    for (const auto& name : classes) {
      auto g = impl_->h5.createGroup("/" + name);
      Impl::ClassBuffers c;
      const auto ch = static_cast<hsize_t>(impl_->channels), t = static_cast<hsize_t>(window);
      const hsize_t s = kDatasetImageSize;
      c.time_series = create_extendible(g, "time_series", H5::PredType::NATIVE_FLOAT, {ch, t});
      if (images) c.image = create_extendible(g, "image", H5::PredType::NATIVE_UINT8, {s, s, 3});
      c.gait = create_extendible(g, "gait", H5::PredType::NATIVE_FLOAT, {2});
      c.stamp = create_extendible(g, "stamp", H5::PredType::NATIVE_DOUBLE, {});
      c.recording = create_extendible(g, "recording", H5::PredType::NATIVE_INT32, {});
      impl_->classes.push_back(std::move(c));
    }
    return 0;
  });
}

DatasetWriter::~DatasetWriter() {
  if (!impl_->finished) {
    try {
      impl_->h5.close();
    } catch (...) {
    }
    std::error_code ec;
    std::filesystem::remove(impl_->tmp, ec);
  }
}

void DatasetWriter::append(int class_index, const float* time_series, const uint8_t* image,
                           const gait::GaitParameters& gait, double stamp, int recording) {
  auto& c = impl_->classes.at(static_cast<size_t>(class_index));
  const size_t ts_size = static_cast<size_t>(impl_->channels) * static_cast<size_t>(impl_->window);
  c.ts.insert(c.ts.end(), time_series, time_series + ts_size);
  if (impl_->images) {
    if (image) {
      c.images.insert(c.images.end(), image, image + kImageBytes);
    } else {
      c.images.resize(c.images.size() + kImageBytes, 0);  // compresses to nothing in the chunk
    }
  }
  c.gaits.push_back(static_cast<float>(gait.step_height));
  c.gaits.push_back(static_cast<float>(gait.hip_splay));
  c.stamps.push_back(stamp);
  c.recordings.push_back(recording);
  ++c.count;
  if (c.stamps.size() >= kChunk) with_file_errors(impl_->file, "writing", [&] { impl_->flush(c); return 0; });
}

void DatasetWriter::finish(const std::vector<RecordingRow>& recordings,
                           const std::vector<float>& mean, const std::vector<float>& std,
                           const gait::LabelTable& labels) {
  with_file_errors(impl_->file, "finishing the dataset", [&] {
    for (auto& c : impl_->classes) impl_->flush(c);
    auto g = impl_->h5.createGroup("/recordings");
    std::vector<std::string> files, terrains;
    std::vector<int32_t> splits;
    std::vector<float> gaits;
    std::vector<int64_t> windows;
    std::vector<double> terms;
    std::vector<uint8_t> images;
    for (const auto& r : recordings) {
      images.push_back(r.images && impl_->images ? 1 : 0);
      files.push_back(r.file);
      terrains.push_back(r.terrain);
      splits.push_back(static_cast<int32_t>(r.split));
      gaits.push_back(static_cast<float>(r.gait.step_height));
      gaits.push_back(static_cast<float>(r.gait.hip_splay));
      windows.push_back(r.windows);
      terms.insert(terms.end(), {r.terms.angular_velocity_rms, r.terms.vertical_acceleration_rms,
                                 r.terms.joint_effort_rms, static_cast<double>(r.terms.samples)});
    }
    const hsize_t n = recordings.size();
    write_strings(g, "file", files);
    write_strings(g, "terrain", terrains);
    write_array(g, "split", H5::PredType::NATIVE_INT32, splits, {n});
    write_array(g, "gait", H5::PredType::NATIVE_FLOAT, gaits, {n, 2});
    write_array(g, "windows", H5::PredType::NATIVE_INT64, windows, {n});
    write_array(g, "terms", H5::PredType::NATIVE_DOUBLE, terms, {n, 4});
    write_array(g, "images", H5::PredType::NATIVE_UINT8, images, {n});
    write_string_attr(g, "split_names", "0 train, 1 val, 2 test");
    write_string_attr(g, "terms_columns",
                      "angular_velocity_rms, vertical_acceleration_rms, joint_effort_rms, samples");
    auto norm = impl_->h5.createGroup("/normalisation");
    const hsize_t c = mean.size();
    write_array(norm, "mean", H5::PredType::NATIVE_FLOAT, mean, {c});
    write_array(norm, "std", H5::PredType::NATIVE_FLOAT, std, {c});
    if (!labels.rows.empty()) write_labels_group(impl_->h5, labels);  // none: no recording had a gait
    impl_->h5.close();
    return 0;
  });
  try {
    util::commit_file(impl_->tmp, impl_->file);
  } catch (const util::FileWriteError& e) {
    throw DatasetError(e.what());
  }
  impl_->finished = true;
}

// ---------------------------------------------------------------------------------- reader ----

struct DatasetReader::Impl {
  std::filesystem::path file;
  H5::H5File h5;
  std::vector<H5::DataSet> time_series, image, recording, stamp;
};

namespace {

void read_labels(const H5::H5File& h5, DatasetInfo& info) {
  if (!h5.nameExists("/labels")) return;
  auto g = h5.openGroup("/labels");
  gait::LabelTable t;
  auto w = read_array<double>(g, "weights", H5::PredType::NATIVE_DOUBLE);
  t.weights = {w.at(0), w.at(1), w.at(2)};
  auto terrains = read_strings(g.openDataSet("terrain"));
  auto gaits = read_array<double>(g, "gait", H5::PredType::NATIVE_DOUBLE);
  auto terms = read_array<double>(g, "terms", H5::PredType::NATIVE_DOUBLE);
  auto normalised = read_array<double>(g, "normalised", H5::PredType::NATIVE_DOUBLE);
  auto cost = read_array<double>(g, "cost", H5::PredType::NATIVE_DOUBLE);
  auto chosen = read_array<uint8_t>(g, "chosen", H5::PredType::NATIVE_UINT8);
  for (size_t i = 0; i < terrains.size(); ++i) {
    gait::CostRow r;
    r.terms.terrain = terrains[i];
    r.terms.gait = {gaits[2 * i], gaits[2 * i + 1]};
    r.terms.angular_velocity_rms = terms[4 * i];
    r.terms.vertical_acceleration_rms = terms[4 * i + 1];
    r.terms.joint_effort_rms = terms[4 * i + 2];
    r.terms.samples = static_cast<uint64_t>(terms[4 * i + 3]);
    r.w = normalised[3 * i], r.a_z = normalised[3 * i + 1], r.j = normalised[3 * i + 2];
    r.cost = cost[i];
    r.chosen = chosen[i] != 0;
    if (std::find(t.terrains.begin(), t.terrains.end(), r.terms.terrain) == t.terrains.end()) {
      t.terrains.push_back(r.terms.terrain);
    }
    if (r.chosen) t.best[r.terms.terrain] = r.terms.gait;
    t.rows.push_back(r);
  }
  info.labels = t;
}

}  // namespace

DatasetReader::DatasetReader(const std::filesystem::path& file) : impl_(std::make_unique<Impl>()) {
  H5::Exception::dontPrint();
  impl_->file = file;
  if (!std::filesystem::exists(file)) throw DatasetError(file.string() + ": no such dataset file");
  with_file_errors(file, "opening the dataset", [&] {
    if (!H5::H5File::isHdf5(file.string())) {
      throw DatasetError(file.string() + ": not an HDF5 file (make one with `crossgait import`)");
    }
    impl_->h5 = H5::H5File(file.string(), H5F_ACC_RDONLY);
    auto root = impl_->h5.openGroup("/");
    if (root.attrExists("format")) {
      if (read_string_attr(root, "format") != kFormatName) {
        throw DatasetError(file.string() + ": not a crossgait dataset");
      }
      int32_t version = 0;
      root.openAttribute("format_version").read(H5::PredType::NATIVE_INT32, &version);
      if (version != kDatasetFormatVersion && version != 1) {
        throw DatasetError(file.string() + ": dataset format version " + std::to_string(version) +
                           ", this build reads version " + std::to_string(kDatasetFormatVersion) +
                           ": re-import the recordings with this build's `crossgait import`");
      }
      info_.format_version = version;
      info_.classes = read_strings_attr(root, "class_names");
      info_.channel_names = read_strings_attr(root, "channel_names");
      root.openAttribute("sample_rate_hz").read(H5::PredType::NATIVE_DOUBLE, &info_.sample_rate_hz);
      info_.source_manifest = read_string_attr(root, "source_manifest");
    } else {
      // The authors' layout: every group holding time_series and image is a class.
      for (hsize_t i = 0; i < root.getNumObjs(); ++i) {
        auto name = root.getObjnameByIdx(i);
        if (root.getObjTypeByIdx(i) != H5G_GROUP) continue;
        auto g = root.openGroup(name);
        if (g.nameExists("time_series") && g.nameExists("image")) info_.classes.push_back(name);
      }
      std::sort(info_.classes.begin(), info_.classes.end());
      if (info_.classes.empty()) {
        throw DatasetError(file.string() + ": no class groups with 'time_series' and 'image'");
      }
    }
    bool first_class = true;
    for (const auto& name : info_.classes) {
      auto g = impl_->h5.openGroup("/" + name);
      if (!g.nameExists("time_series")) throw DatasetError(file.string() + ": /" + name + " holds no time_series");
      auto ts = g.openDataSet("time_series");
      const bool has_image = g.nameExists("image");
      if (first_class) info_.images = has_image;
      first_class = false;
      if (has_image != info_.images) {
        throw DatasetError(file.string() + ": /" + name + (has_image ? " holds" : " lacks") +
                           " an image dataset, unlike the first terrain: a damaged file? re-import it");
      }
      hsize_t ts_dims[3] = {0, 0, 0}, im_dims[4] = {0, kDatasetImageSize, kDatasetImageSize, 3};
      H5::DataSet im;
      if (has_image) im = g.openDataSet("image");
      if (ts.getSpace().getSimpleExtentNdims() != 3 || (has_image && im.getSpace().getSimpleExtentNdims() != 4)) {
        throw DatasetError(file.string() + ": /" + name + " must hold time_series [N, C, T] and image [N, H, W, 3]");
      }
      ts.getSpace().getSimpleExtentDims(ts_dims);
      if (has_image) {
        im.getSpace().getSimpleExtentDims(im_dims);
      } else {
        im_dims[0] = ts_dims[0];
      }
      if (ts_dims[0] != im_dims[0] || im_dims[1] != kDatasetImageSize || im_dims[2] != kDatasetImageSize ||
          im_dims[3] != 3) {
        throw DatasetError(file.string() + ": /" + name + ": time_series and image disagree (" +
                           std::to_string(ts_dims[0]) + " vs " + std::to_string(im_dims[0]) +
                           " rows) or images are not 224x224x3");
      }
      info_.channels = static_cast<int>(ts_dims[1]);
      info_.window = static_cast<int>(ts_dims[2]);
      info_.counts.push_back(static_cast<int64_t>(ts_dims[0]));
      impl_->time_series.push_back(ts);
      impl_->image.push_back(im);
      if (g.nameExists("recording")) impl_->recording.push_back(g.openDataSet("recording"));
      if (g.nameExists("stamp")) impl_->stamp.push_back(g.openDataSet("stamp"));
    }
    if (info_.channel_names.empty()) {
      info_.channel_names = channel_names({});
      for (int j = 6; j < info_.channels; ++j) info_.channel_names.push_back("effort/" + std::to_string(j - 6));
    }
    if (impl_->h5.nameExists("/recordings")) {
      auto g = impl_->h5.openGroup("/recordings");
      auto files = read_strings(g.openDataSet("file"));
      auto terrains = read_strings(g.openDataSet("terrain"));
      auto splits = read_array<int32_t>(g, "split", H5::PredType::NATIVE_INT32);
      auto gaits = read_array<float>(g, "gait", H5::PredType::NATIVE_FLOAT);
      auto windows = read_array<int64_t>(g, "windows", H5::PredType::NATIVE_INT64);
      auto terms = read_array<double>(g, "terms", H5::PredType::NATIVE_DOUBLE);
      std::vector<uint8_t> images(files.size(), info_.images ? 1 : 0);  // version 1: every recording had a camera
      if (g.nameExists("images")) images = read_array<uint8_t>(g, "images", H5::PredType::NATIVE_UINT8);
      for (size_t i = 0; i < files.size(); ++i) {
        RecordingRow r{files[i], terrains[i], static_cast<Split>(splits[i]),
                       {gaits[2 * i], gaits[2 * i + 1]}, windows[i], {}};
        r.terms = {terrains[i], r.gait, terms[4 * i], terms[4 * i + 1], terms[4 * i + 2],
                   static_cast<uint64_t>(terms[4 * i + 3])};
        r.images = images.at(i) != 0;
        info_.recordings.push_back(r);
      }
    }
    if (impl_->h5.nameExists("/normalisation")) {
      auto g = impl_->h5.openGroup("/normalisation");
      info_.mean = read_array<float>(g, "mean", H5::PredType::NATIVE_FLOAT);
      info_.std = read_array<float>(g, "std", H5::PredType::NATIVE_FLOAT);
    }
    read_labels(impl_->h5, info_);
    return 0;
  });
}

DatasetReader::~DatasetReader() = default;

void DatasetReader::read(int class_index, int64_t index, float* time_series, uint8_t* image) const {
  const auto c = static_cast<size_t>(class_index);
  if (c >= info_.classes.size() || index < 0 || index >= info_.counts[c]) {
    throw DatasetError(impl_->file.string() + ": window " + std::to_string(index) + " of class " +
                       std::to_string(class_index) + " does not exist");
  }
  with_file_errors(impl_->file, "reading a window", [&] {
    auto read_row = [&](const H5::DataSet& ds, const H5::PredType& type, void* out) {
      auto space = ds.getSpace();
      const int rank = space.getSimpleExtentNdims();
      std::vector<hsize_t> dims(static_cast<size_t>(rank)), offset(static_cast<size_t>(rank), 0);
      space.getSimpleExtentDims(dims.data());
      dims[0] = 1;
      offset[0] = static_cast<hsize_t>(index);
      space.selectHyperslab(H5S_SELECT_SET, dims.data(), offset.data());
      H5::DataSpace memory(rank, dims.data());
      ds.read(out, type, memory, space);
    };
    if (time_series) read_row(impl_->time_series[c], H5::PredType::NATIVE_FLOAT, time_series);
    if (image) {
      if (!info_.images) {
        throw DatasetError(impl_->file.string() + ": holds no camera images (its recordings had no camera): "
                           "only the time-series stages and the no_vision variant train on it");
      }
      read_row(impl_->image[c], H5::PredType::NATIVE_UINT8, image);
    }
    return 0;
  });
}

namespace {

// Row `index` of a per-class dataset of scalars.
template <class T>
T read_scalar(const std::filesystem::path& file, const char* what, const H5::DataSet& ds, int64_t index,
              const H5::PredType& type) {
  T value{};
  with_file_errors(file, what, [&] {
    auto space = ds.getSpace();
    hsize_t one = 1, offset = static_cast<hsize_t>(index);
    space.selectHyperslab(H5S_SELECT_SET, &one, &offset);
    H5::DataSpace memory(1, &one);
    ds.read(&value, type, memory, space);
    return 0;
  });
  return value;
}

}  // namespace

int DatasetReader::recording_of(int class_index, int64_t index) const {
  if (impl_->recording.empty()) return -1;
  return read_scalar<int32_t>(impl_->file, "reading a recording index", impl_->recording.at(static_cast<size_t>(class_index)),
                              index, H5::PredType::NATIVE_INT32);
}

double DatasetReader::stamp_of(int class_index, int64_t index) const {
  if (impl_->stamp.empty()) return std::numeric_limits<double>::quiet_NaN();
  return read_scalar<double>(impl_->file, "reading a window's stamp", impl_->stamp.at(static_cast<size_t>(class_index)),
                             index, H5::PredType::NATIVE_DOUBLE);
}

void write_labels(const std::filesystem::path& file, const gait::LabelTable& table) {
  H5::Exception::dontPrint();
  with_file_errors(file, "writing the label table", [&] {
    H5::H5File h5(file.string(), H5F_ACC_RDWR);
    write_labels_group(h5, table);
    return 0;
  });
}

}  // namespace crossgait::data
