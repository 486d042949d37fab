#include "crossgait/gait/gait_cost.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <set>
#include <sstream>
#include <stdexcept>
#include <utility>

namespace crossgait::gait {

TrialTerms trial_terms(const std::string& terrain, const GaitParameters& gait,
                       const std::vector<std::vector<double>>& ch) {
  if (ch.size() < 7 || ch[0].empty()) {
    throw std::invalid_argument("trial_terms: need acc, gyro and at least one effort channel");
  }
  const size_t n = ch[0].size();
  TrialTerms t{terrain, gait};
  t.samples = n;
  double mean_az = 0;
  for (double a : ch[2]) mean_az += a / static_cast<double>(n);
  double w2 = 0, a2 = 0, j2 = 0;
  for (size_t k = 0; k < n; ++k) {
    w2 += ch[3][k] * ch[3][k] + ch[4][k] * ch[4][k] + ch[5][k] * ch[5][k];
    a2 += (ch[2][k] - mean_az) * (ch[2][k] - mean_az);
    for (size_t c = 6; c < ch.size(); ++c) j2 += ch[c][k] * ch[c][k];
  }
  t.angular_velocity_rms = std::sqrt(w2 / static_cast<double>(n));
  t.vertical_acceleration_rms = std::sqrt(a2 / static_cast<double>(n));
  t.joint_effort_rms = std::sqrt(j2 / static_cast<double>(n * (ch.size() - 6)));
  return t;
}

LabelTable compute_labels(const std::vector<TrialTerms>& trials, const CostConfig& weights) {
  LabelTable table;
  table.weights = weights;
  // Merge repeated (terrain, gait) trials: RMS over their pooled samples.
  for (const auto& t : trials) {
    if (t.samples == 0) continue;
    auto same = std::find_if(table.rows.begin(), table.rows.end(), [&](const CostRow& r) {
      return r.terms.terrain == t.terrain && r.terms.gait.step_height == t.gait.step_height &&
             r.terms.gait.hip_splay == t.gait.hip_splay;
    });
    if (same == table.rows.end()) {
      table.rows.push_back({t});
      if (std::find(table.terrains.begin(), table.terrains.end(), t.terrain) == table.terrains.end()) {
        table.terrains.push_back(t.terrain);
      }
      continue;
    }
    auto& m = same->terms;
    const double n0 = static_cast<double>(m.samples), n1 = static_cast<double>(t.samples);
    auto pool = [&](double a, double b) { return std::sqrt((n0 * a * a + n1 * b * b) / (n0 + n1)); };
    m.angular_velocity_rms = pool(m.angular_velocity_rms, t.angular_velocity_rms);
    m.vertical_acceleration_rms = pool(m.vertical_acceleration_rms, t.vertical_acceleration_rms);
    m.joint_effort_rms = pool(m.joint_effort_rms, t.joint_effort_rms);
    m.samples += t.samples;
  }
  if (table.rows.empty()) throw std::invalid_argument("compute_labels: no trials");
  double mw = 0, ma = 0, mj = 0;
  for (const auto& r : table.rows) {
    mw += r.terms.angular_velocity_rms;
    ma += r.terms.vertical_acceleration_rms;
    mj += r.terms.joint_effort_rms;
  }
  const double n = static_cast<double>(table.rows.size());
  mw /= n, ma /= n, mj /= n;
  auto normalised = [](double x, double mean) { return mean > 0 ? x / mean : 0.0; };
  for (auto& r : table.rows) {
    r.w = normalised(r.terms.angular_velocity_rms, mw);
    r.a_z = normalised(r.terms.vertical_acceleration_rms, ma);
    r.j = normalised(r.terms.joint_effort_rms, mj);
    r.cost = std::exp(weights.alpha * r.w + weights.beta * r.a_z + weights.gamma * r.j);
  }
  for (const auto& terrain : table.terrains) {
    CostRow* best = nullptr;
    for (auto& r : table.rows) {
      if (r.terms.terrain == terrain && (best == nullptr || r.cost < best->cost)) best = &r;
    }
    best->chosen = true;
    table.best[terrain] = best->terms.gait;
  }
  return table;
}

namespace {

// Mean and sample standard deviation (0 for fewer than two values) of a non-empty list.
std::pair<double, double> mean_and_sample_std(const std::vector<double>& values) {
  double mean = 0, sq = 0;
  for (double v : values) mean += v;
  mean /= static_cast<double>(values.size());
  for (double v : values) sq += (v - mean) * (v - mean);
  return {mean, values.size() > 1 ? std::sqrt(sq / static_cast<double>(values.size() - 1)) : 0.0};
}

}  // namespace

CostSpread cost_spread(const std::vector<LabelTable>& tables) {
  if (tables.empty()) throw std::invalid_argument("cost_spread: no tables");
  CostSpread out;
  const auto same = [](const GaitParameters& a, const GaitParameters& b) {
    return a.step_height == b.step_height && a.hip_splay == b.hip_splay;
  };
  for (const auto& terrain : tables.front().terrains) {
    // Every gait any seed measured on this terrain, in first-seen order.
    std::vector<GaitParameters> gaits;
    for (const auto& t : tables) {
      for (const auto& r : t.rows) {
        if (r.terms.terrain != terrain) continue;
        if (std::none_of(gaits.begin(), gaits.end(), [&](const GaitParameters& g) { return same(g, r.terms.gait); })) {
          gaits.push_back(r.terms.gait);
        }
      }
    }
    const size_t first_cell = out.cells.size();
    for (const auto& g : gaits) {
      std::vector<double> costs;
      for (const auto& t : tables) {
        for (const auto& r : t.rows) {
          if (r.terms.terrain == terrain && same(r.terms.gait, g)) costs.push_back(r.cost);
        }
      }
      const auto [mean, std] = mean_and_sample_std(costs);
      out.cells.push_back({terrain, g, mean, std, static_cast<int>(costs.size())});
    }
    TerrainSpread ts;
    ts.terrain = terrain;
    const CellSpread *best = nullptr, *second = nullptr;
    for (size_t i = first_cell; i < out.cells.size(); ++i) {
      const auto& cell = out.cells[i];
      if (cell.seeds != static_cast<int>(tables.size())) continue;
      if (!best || cell.mean < best->mean) {
        second = best;
        best = &cell;
      } else if (!second || cell.mean < second->mean) {
        second = &cell;
      }
    }
    if (!best) throw std::invalid_argument("cost_spread: no gait on " + terrain + " was usable in every seed");
    ts.best = best->gait;
    ts.best_mean = best->mean;
    if (second) {
      ts.runner_up = second->gait;
      ts.runner_up_mean = second->mean;
      ts.margin = second->mean - best->mean;
      ts.spread = std::max(best->std, second->std);
      std::vector<double> differences;
      for (const auto& t : tables) {
        double b = NAN, r = NAN;
        for (const auto& row : t.rows) {
          if (row.terms.terrain != terrain) continue;
          if (same(row.terms.gait, best->gait)) b = row.cost;
          if (same(row.terms.gait, second->gait)) r = row.cost;
        }
        differences.push_back(r - b);  // both are in every seed's table
      }
      ts.margin_spread = mean_and_sample_std(differences).second;
    } else {
      ts.margin = INFINITY;
      ts.spread = best->std;
    }
    ts.clear = ts.margin > 0 && ts.margin > ts.margin_spread;
    for (const auto& t : tables) {
      const auto it = t.best.find(terrain);
      if (it != t.best.end()) ts.per_seed_best.push_back(it->second);
    }
    out.terrains.push_back(ts);
  }
  return out;
}

std::string label_table_csv(const LabelTable& table) {
  std::ostringstream out;
  out << std::setprecision(8);
  out << "terrain,step_height_m,hip_splay_m,angular_velocity_rms,vertical_acceleration_rms,"
         "joint_effort_rms,w_norm,az_norm,j_norm,cost,chosen\n";
  for (const auto& r : table.rows) {
    out << r.terms.terrain << "," << r.terms.gait.step_height << "," << r.terms.gait.hip_splay
        << "," << r.terms.angular_velocity_rms << "," << r.terms.vertical_acceleration_rms << ","
        << r.terms.joint_effort_rms << "," << r.w << "," << r.a_z << "," << r.j << "," << r.cost
        << "," << (r.chosen ? 1 : 0) << "\n";
  }
  return out.str();
}

std::string label_table_yaml(const LabelTable& table) {
  std::ostringstream out;
  out << std::setprecision(8);
  out << "# gait labels: the lowest-cost gait per terrain, paper eq. (6)\n";
  out << "weights: {alpha: " << table.weights.alpha << ", beta: " << table.weights.beta
      << ", gamma: " << table.weights.gamma << "}\n";
  out << "labels:\n";
  for (const auto& terrain : table.terrains) {
    const auto& g = table.best.at(terrain);
    out << "  " << terrain << ": {step_height: " << g.step_height << ", hip_splay: " << g.hip_splay
        << "}\n";
  }
  return out.str();
}

namespace {

// One terrain's heat map: cells over the recorded grid, colour = cost (blue low), chosen circled.
cv::Mat heatmap(const LabelTable& table, const std::string& terrain) {
  std::set<double> heights, splays;
  double lo = 1e300, hi = -1e300;
  for (const auto& r : table.rows) {
    if (r.terms.terrain != terrain) continue;
    heights.insert(r.terms.gait.step_height);
    splays.insert(r.terms.gait.hip_splay);
    lo = std::min(lo, r.cost);
    hi = std::max(hi, r.cost);
  }
  const int cell = 56, left = 70, top = 40, bottom = 50, right = 20;
  const int nx = static_cast<int>(heights.size()), ny = static_cast<int>(splays.size());
  cv::Mat img(top + ny * cell + bottom, left + nx * cell + right, CV_8UC3, cv::Scalar(255, 255, 255));
  std::vector<double> hx(heights.begin(), heights.end()), sy(splays.begin(), splays.end());
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  for (const auto& r : table.rows) {
    if (r.terms.terrain != terrain) continue;
    const int ix = static_cast<int>(std::find(hx.begin(), hx.end(), r.terms.gait.step_height) - hx.begin());
    const int iy = static_cast<int>(std::find(sy.begin(), sy.end(), r.terms.gait.hip_splay) - sy.begin());
    const double u = hi > lo ? (r.cost - lo) / (hi - lo) : 0.0;
    cv::Mat one(1, 1, CV_8UC1, cv::Scalar(static_cast<int>(255 * u)));
    cv::Mat colour;
    cv::applyColorMap(one, colour, cv::COLORMAP_VIRIDIS);
    const cv::Point p0(left + ix * cell, top + (ny - 1 - iy) * cell);  // splay grows upwards
    cv::rectangle(img, cv::Rect(p0, cv::Size(cell, cell)), cv::Scalar(colour.at<cv::Vec3b>(0, 0)), cv::FILLED);
    std::ostringstream v;
    v << std::fixed << std::setprecision(2) << r.cost;
    cv::putText(img, v.str(), p0 + cv::Point(8, cell / 2 + 5), font, 0.4,
                u > 0.6 ? cv::Scalar(0, 0, 0) : cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    if (r.chosen) {
      cv::circle(img, p0 + cv::Point(cell / 2, cell / 2), cell / 2 - 3, cv::Scalar(0, 200, 0), 3, cv::LINE_AA);
    }
  }
  for (int ix = 0; ix < nx; ++ix) {
    std::ostringstream v;
    v << std::fixed << std::setprecision(2) << hx[static_cast<size_t>(ix)];
    cv::putText(img, v.str(), cv::Point(left + ix * cell + 12, top + ny * cell + 18), font, 0.4,
                cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  for (int iy = 0; iy < ny; ++iy) {
    std::ostringstream v;
    v << std::fixed << std::setprecision(2) << sy[static_cast<size_t>(iy)];
    cv::putText(img, v.str(), cv::Point(left - 40, top + (ny - 1 - iy) * cell + cell / 2 + 5), font,
                0.4, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  cv::putText(img, terrain, cv::Point(left, 25), font, 0.6, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::putText(img, "step height (m)", cv::Point(left, top + ny * cell + 40), font, 0.45,
              cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::Mat label(20, img.rows, CV_8UC3, cv::Scalar(255, 255, 255));
  cv::putText(label, "hip splay (m)", cv::Point(top + 10, 15), font, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::rotate(label, label, cv::ROTATE_90_COUNTERCLOCKWISE);
  label.copyTo(img(cv::Rect(2, 0, label.cols, label.rows)));
  return img;
}

}  // namespace

std::vector<std::filesystem::path> draw_cost_heatmaps(const LabelTable& table,
                                                      const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir);
  std::vector<std::filesystem::path> written;
  std::vector<cv::Mat> panels;
  for (const auto& terrain : table.terrains) {
    auto img = heatmap(table, terrain);
    auto file = dir / ("cost_" + terrain + ".png");
    if (!cv::imwrite(file.string(), img)) throw std::runtime_error(file.string() + ": cannot write PNG");
    written.push_back(file);
    panels.push_back(img);
  }
  // All terrains side by side (padded to the tallest), as in the paper's figure.
  int height = 0;
  for (const auto& p : panels) height = std::max(height, p.rows);
  for (auto& p : panels) {
    cv::copyMakeBorder(p, p, 0, height - p.rows, 0, 0, cv::BORDER_CONSTANT, cv::Scalar(255, 255, 255));
  }
  cv::Mat all;
  cv::hconcat(panels, all);
  auto file = dir / "cost_all.png";
  if (!cv::imwrite(file.string(), all)) throw std::runtime_error(file.string() + ": cannot write PNG");
  written.push_back(file);
  return written;
}

}  // namespace crossgait::gait
