// eval scenarios: Table II, the four closed-loop scenarios for every method (eval/scenario_eval.h).
#include <iostream>
#include <tuple>
#include <sstream>

#include "crossgait/cli/common.h"
#include "crossgait/config/methods.h"
#include "crossgait/eval/scenario_eval.h"

namespace crossgait::cli {

namespace {

std::vector<int> parse_ids(const std::string& text) {
  std::vector<int> ids;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      size_t used = 0;
      ids.push_back(std::stoi(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw CLI::ValidationError("--scenarios", "'" + text + "': expected scenario ids like 1,2,3,4");
    }
  }
  return ids;
}

std::vector<std::string> parse_list(const std::string& text) {
  std::vector<std::string> items;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    if (!item.empty()) items.push_back(item);
  }
  return items;
}

}  // namespace

void add_eval_scenarios_command(CLI::App& eval) {
  auto* cmd = eval.add_subcommand("scenarios", "Table II: the four closed-loop scenarios for every method");
  struct Args {
    std::string model, out, scenarios = "1,2,3,4", methods, fixed_gait = "0.12,0.09";
    int trials = 10;
    unsigned first_seed = 0;
    double speed = 0.5;
    bool video = false;
    std::string shard;
    int threads = 0;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("--model", a->model,
                  "CROSS-GAiT bundle RUN/model (ablations from RUN/variants/*/model); not needed for the "
                  "oracle, fixed and baseline rows alone");
  cmd->add_option("--out", a->out, "Output folder (default RUN/eval/scenarios; needed without --model)");
  cmd->add_option("--trials", a->trials, "Trials (seeds) per scenario and method (default 10)")->check(CLI::Range(1, 1000));
  cmd->add_option("--first-seed", a->first_seed,
                  "Trials use seeds N, N+1, ... (default 0): tune on some seeds, report on seeds not looked at");
  cmd->add_option("--scenarios", a->scenarios, "Scenario ids, comma-separated (default 1,2,3,4)");
  std::string keys;
  for (const auto& m : table_ii_methods()) keys += (keys.empty() ? "" : ", ") + m.key;
  cmd->add_option("--methods", a->methods, "Methods, comma-separated (default all): " + keys);
  cmd->add_option("--fixed-gait", a->fixed_gait, "The fixed built-in gait STEP,SPLAY in m (default 0.12,0.09)");
  cmd->add_option("--speed", a->speed, "Forward speed command, m/s (default 0.5)")->check(CLI::Range(0.05, 1.5));
  cmd->add_flag("--video", a->video, "Also record the first CROSS-GAiT trial of each scenario (mp4)");
  cmd->add_option("--shard", a->shard,
                  "K/N: run only shard K of N (0-based) of the trials, for N processes or machines sharing --out; "
                  "the last to finish writes the table");
  cmd->add_option("--threads", a->threads,
                  "The learned methods' vision-encoder threads (default: the bundle's runtime.threads; with --shard K/N, "
                  "the machine's cores / N, as shards on one machine share its cores)")
      ->check(CLI::Range(1, 256));
  cmd->callback([a] {
    eval::ScenarioEvalOptions o;
    if (a->model.empty() && a->out.empty()) {
      throw CLI::ValidationError("--out", "without --model, give the output folder with --out");
    }
    if (!a->model.empty()) {
      o.model = std::filesystem::path(a->model).lexically_normal();
      if (o.model.filename().empty()) o.model = o.model.parent_path();  // "run/model/"
    }
    o.out = a->out.empty() ? o.model.parent_path() / "eval" / "scenarios" : std::filesystem::path(a->out);
    o.scenarios = parse_ids(a->scenarios);
    o.methods = parse_list(a->methods);
    o.trials = a->trials;
    o.first_seed = a->first_seed;
    o.fixed_gait = sim::parse_gait(a->fixed_gait);
    o.forward_speed = a->speed;
    o.video = a->video;
    if (!a->shard.empty()) std::tie(o.shard, o.shards) = parse_shard(a->shard);
    o.threads = a->threads;
    o.on_message = [](const std::string& s) { std::cerr << s << "\n"; };
    const auto r = eval::evaluate_scenarios(o);
    if (!r.complete) {
      std::cout << "shard " << o.shard << "/" << o.shards << ": " << r.trials.size()
                << " trials of the evaluation are done so far in " << o.out.string() << "/; the table comes once all are\n";
      return;
    }
    std::cout << "\nTable II (" << o.trials << " trials per scenario and method, seeds " << o.first_seed << "-"
              << o.first_seed + static_cast<unsigned>(o.trials) - 1 << "; metrics over successful trials)\n\n"
              << r.table_markdown << "\nUnseen terrains\n\n"
              << r.unseen_markdown << "\nwritten to " << o.out.string() << "/ (table.md, results.csv, "
              << "gaits_scenario*.png, trajectories/, unseen.md" << (o.video ? ", videos/" : "") << ")\n";
  });
}

}  // namespace crossgait::cli
