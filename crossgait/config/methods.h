// Every method crossgait trains or evaluates, in one table: the key that names it (train
// --variant, the run folder, the results files), the fusion its model trains, and its rows in
// the paper's Table I (embeddings) and Table II (closed loop). The trainer and both evaluations
// read this table; nothing else lists the methods.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace crossgait {

struct Method {
  std::string key;             // cross_gait, no_vision, ..., pronav, fixed, oracle
  std::string fusion;          // fusion.variant of its model; empty: a method without a model
  int table_i_row = 0;         // 1-based row in Table I; 0: not in Table I
  std::string table_i_label;
  int table_ii_row = 0;        // 1-based row in Table II; 0: not in Table II
  std::string table_ii_label;

  // Learned methods have a model, trained by `crossgait train --variant <key>`.
  bool learned() const { return !fusion.empty(); }
};

// CROSS-GAiT itself: its model is RUN/model, every other learned method's RUN/variants/<key>/model.
inline constexpr std::string_view kCrossGait = "cross_gait";

// Every method: CROSS-GAiT, its ablations and STERLING (the learned ones, in the order of
// fusion.variant's values), then the baselines without a model.
const std::vector<Method>& methods();
// The learned methods, in methods()' order: the trainer's variants.
const std::vector<Method>& learned_methods();
// The rows of Table I and of Table II, each in the paper's order.
const std::vector<Method>& table_i_methods();
const std::vector<Method>& table_ii_methods();

// The method of a key, or nullptr.
const Method* find_method(std::string_view key);
// Whether a key names a learned method (false for unknown keys).
inline bool is_learned_method(std::string_view key) {
  const Method* m = find_method(key);
  return m && m->learned();
}
// The learned method whose model trains this fusion, or nullptr.
const Method* method_of_fusion(std::string_view fusion);
// Every fusion a model can train (the valid values of fusion.variant).
std::vector<std::string> fusion_kinds();

}  // namespace crossgait
