// The method table: the tables' rows keep the paper's order and every learned method trains a
// fusion of its own.
#include "crossgait/config/methods.h"

#include <gtest/gtest.h>

#include <set>

namespace crossgait {
namespace {

std::vector<std::string> keys_of(const std::vector<Method>& methods) {
  std::vector<std::string> keys;
  for (const auto& m : methods) keys.push_back(m.key);
  return keys;
}

TEST(Methods, TheTablesListTheirRowsInThePapersOrder) {
  EXPECT_EQ(keys_of(table_i_methods()),
            (std::vector<std::string>{"sterling", "no_vision", "no_proprio", "mlp", "cross_gait", "features"}));
  EXPECT_EQ(keys_of(table_ii_methods()), (std::vector<std::string>{"pronav", "amco", "no_proprio", "no_vision",
                                                                   "cross_gait", "fixed", "oracle"}));
  EXPECT_EQ(find_method(kCrossGait)->table_i_label, "CROSS-GAiT (ours)");
  EXPECT_EQ(find_method("no_vision")->table_ii_label, "CROSS-GAiT w/o vision");
  // Table I scores models, and one classical row without a model.
  for (const auto& m : table_i_methods()) EXPECT_EQ(m.learned(), m.key != "features") << m.key;
  EXPECT_EQ(find_method("transformer"), nullptr);
}

TEST(Methods, EveryLearnedMethodTrainsAFusionOfItsOwn) {
  EXPECT_EQ(keys_of(learned_methods()).front(), kCrossGait);
  std::set<std::string> fusions;
  for (const auto& m : learned_methods()) {
    fusions.insert(m.fusion);
    EXPECT_EQ(method_of_fusion(m.fusion)->key, m.key);
  }
  EXPECT_EQ(fusions.size(), learned_methods().size());
  EXPECT_EQ(fusion_kinds(), (std::vector<std::string>{"cross_attention", "mlp", "ts_only", "image_only", "sterling"}));
  EXPECT_EQ(method_of_fusion(""), nullptr);
}

}  // namespace
}  // namespace crossgait
