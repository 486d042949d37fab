#include "crossgait/config/methods.h"

#include <algorithm>

namespace crossgait {

const std::vector<Method>& methods() {
  // Table I's labels are the paper's Table I rows; Table II's spell the ablations out.
  static const std::vector<Method> all = {
      // key, fusion, Table I row and label, Table II row and label
      {std::string(kCrossGait), "cross_attention", 5, "CROSS-GAiT (ours)", 5, "CROSS-GAiT"},
      {"mlp", "mlp", 4, "CROSS-GAiT w MLP", 0, ""},
      {"no_vision", "ts_only", 2, "CROSS-GAiT w/o Vision", 4, "CROSS-GAiT w/o vision"},
      {"no_proprio", "image_only", 3, "CROSS-GAiT w/o Prop.", 3, "CROSS-GAiT w/o proprioception"},
      {"sterling", "sterling", 1, "STERLING", 0, ""},
      {"pronav", "", 0, "", 1, "ProNav-like"},
      {"amco", "", 0, "", 2, "AMCO-like"},
      {"fixed", "", 0, "", 6, "fixed built-in gait"},
      {"oracle", "", 0, "", 7, "terrain oracle (ground truth)"},
      // Table I's classical reference: an SVC on hand-made features of the windows, no model.
      {"features", "", 6, "Hand-made features (no learning)", 0, ""},
  };
  return all;
}

namespace {

std::vector<Method> rows_of(int Method::*row) {
  std::vector<Method> rows;
  for (const auto& m : methods()) {
    if (m.*row > 0) rows.push_back(m);
  }
  std::sort(rows.begin(), rows.end(), [&](const Method& a, const Method& b) { return a.*row < b.*row; });
  return rows;
}

}  // namespace

const std::vector<Method>& learned_methods() {
  static const auto learned = [] {
    std::vector<Method> out;
    for (const auto& m : methods()) {
      if (m.learned()) out.push_back(m);
    }
    return out;
  }();
  return learned;
}

const std::vector<Method>& table_i_methods() {
  static const auto rows = rows_of(&Method::table_i_row);
  return rows;
}

const std::vector<Method>& table_ii_methods() {
  static const auto rows = rows_of(&Method::table_ii_row);
  return rows;
}

const Method* find_method(std::string_view key) {
  for (const auto& m : methods()) {
    if (m.key == key) return &m;
  }
  return nullptr;
}

const Method* method_of_fusion(std::string_view fusion) {
  for (const auto& m : methods()) {
    if (m.learned() && m.fusion == fusion) return &m;
  }
  return nullptr;
}

std::vector<std::string> fusion_kinds() {
  std::vector<std::string> kinds;
  for (const auto& m : learned_methods()) kinds.push_back(m.fusion);
  return kinds;
}

}  // namespace crossgait
