#include "crossgait/sim/gait_source.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <sstream>
#include <stdexcept>

#include "crossgait/sim/terrain.h"

namespace crossgait::sim {

std::string FixedGait::name() const {
  std::ostringstream s;
  s << "fixed(" << gait_.step_height << "," << gait_.hip_splay << ")";
  return s.str();
}

ScriptedGait::ScriptedGait(std::vector<Segment> segments) : segments_(std::move(segments)) {
  if (segments_.empty()) throw std::invalid_argument("ScriptedGait: give at least one segment");
  for (size_t i = 1; i < segments_.size(); ++i) {
    if (segments_[i].start < segments_[i - 1].start) {
      throw std::invalid_argument("ScriptedGait: segment " + std::to_string(i) + " starts before the previous one");
    }
  }
}

gait::GaitParameters ScriptedGait::gait(const GaitQuery& query) {
  auto it = std::upper_bound(segments_.begin(), segments_.end(), query.stamp,
                             [](double t, const Segment& s) { return t < s.start; });
  return it == segments_.begin() ? segments_.front().gait : std::prev(it)->gait;
}

TerrainOracleGait::TerrainOracleGait(std::map<std::string, gait::GaitParameters> table,
                                     gait::GaitParameters fallback)
    : table_(std::move(table)), fallback_(fallback) {}

gait::GaitParameters TerrainOracleGait::gait(const GaitQuery& query) {
  auto lookup = [&](const std::string& name) {
    if (name.empty()) return std::optional<gait::GaitParameters>{};
    const auto it = find_terrain_entry(table_, name);
    return std::optional<gait::GaitParameters>(it == table_.end() ? fallback_ : it->second);
  };
  std::optional<gait::GaitParameters> result;
  for (const auto* name : {&query.terrain, &query.terrain_ahead, &query.terrain_behind}) {
    const auto g = lookup(*name);
    if (!g) continue;
    if (!result) {
      result = g;
    } else {
      result->step_height = std::max(result->step_height, g->step_height);
      result->hip_splay = std::max(result->hip_splay, g->hip_splay);
    }
  }
  return result ? *result : fallback_;
}

std::map<std::string, gait::GaitParameters>::const_iterator find_terrain_entry(
    const std::map<std::string, gait::GaitParameters>& table, const std::string& name) {
  const auto it = table.find(name);
  return it != table.end() ? it : table.find(terrain(name).name);
}

std::map<std::string, gait::GaitParameters> default_oracle_table() {
  // Lowest mean eq. (6) cost per terrain on the 4 x 5 grid (sim grid --seconds 30 --speeds 0.5
  // --seeds 3 over all seven terrains; docs/simulator.md).
  return {{"hard", {0.03, 0.05}},  {"grass", {0.03, 0.09}},   {"vegetation", {0.21, 0.17}},
          {"sand", {0.03, 0.17}},  {"pebbles", {0.03, 0.13}}, {"mulch", {0.03, 0.09}},
          {"rocks", {0.03, 0.17}}};
}

gait::GaitParameters parse_gait(const std::string& text) {
  std::istringstream in(text);
  double h = NAN, s = NAN;
  char comma = 0;
  in >> h >> comma >> s;
  if (!in || comma != ',' || !(in >> std::ws).eof() || !std::isfinite(h) || !std::isfinite(s) || h < 0 ||
      s < 0 || h > 0.5 || s > 0.4) {
    throw SimError("bad gait '" + text + "': expected STEP_HEIGHT,HIP_SPLAY in metres, e.g. 0.21,0.05 "
                   "(step height 0-0.5, hip splay 0-0.4)");
  }
  return {h, s};
}

}  // namespace crossgait::sim
