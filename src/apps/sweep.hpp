#pragma once
/// Robustness sweeps (issue 12): time trials with the plant's parameters drawn per seed inside
/// set ranges, none of which the estimator or the controllers know. Each run is deterministic by
/// its seed; runs go to `threads` workers; a sweep can be split into shards (I of N) for a batch
/// engine, whose JSON lines `merge` turns into the same summary as one machine's.
#include <algorithm>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "ars/sim/scenario.hpp"

namespace ars::apps {

/// The ranges a sweep draws the plant from, uniformly and independently (issue 12's mismatch).
struct PlantRanges {
  double tyre_peak_min = 0.90, tyre_peak_max = 1.00;               ///< [-]
  double mass_min = 1.00, mass_max = 1.05;                         ///< [-]
  double stiffness_min = 0.85, stiffness_max = 1.00;               ///< [-]
  double latency_min = 0.0, latency_max = 0.020;                   ///< extra actuation latency [s]
  double steering_offset_share = 0.01;  ///< |offset| up to this share of delta_max [-]
};

/// The plant overrides of one seed (its own generator, so a seed replays whatever the shard).
[[nodiscard]] sim::PlantOverrides draw_plant(std::uint64_t seed, const PlantRanges& r, double delta_max);

struct SweepSettings {
  /// A time-trial scenario's name, or "time_trial" for the three tracks' (seed k runs the
  /// (k mod 3)-th of road, lvms, ims).
  std::string target = "time_trial";
  std::vector<std::uint64_t> seeds;
  int threads = 1;      ///< workers (1 .. 256)
  int shard_index = 0;  ///< this shard, 0 .. shard_count - 1: every shard_count-th seed of the list
  int shard_count = 1;  ///< (1 .. 100000)
  PlantRanges ranges{};
  /// Scenario params set on every run (the driver's knobs, e.g. grip_min_samples), over the
  /// scenario's own.
  std::map<std::string, double> params;
  /// Where each run's outputs go (the log, the summary and the plots of `ars-sim run --out`), in
  /// a folder per seed, `seed_<N>`; empty: none are written.
  std::string out_dir;
};

/// One run of a sweep: what it was and what came out.
struct SweepRun {
  std::uint64_t seed = 0;
  std::string scenario;
  sim::PlantOverrides plant{};
  std::string status;
  int track_limit_violations = 0;
  bool spun = false;
  double cte_abs_max_m = 0.0;  ///< [m] on the ego's line
  double lap_time_s = 0.0;     ///< the flying lap; +inf without one
  double ideal_lap_time_s = 0.0;  ///< on the same line at the plant's tyre peak
  [[nodiscard]] double lap_ratio() const { return lap_time_s / ideal_lap_time_s; }
};

/// "1-50", "7", "1,4,10-12": seeds in the given order; throws std::invalid_argument naming the
/// bad part, or when more than max_seeds would be run.
[[nodiscard]] std::vector<std::uint64_t> parse_seeds(const std::string& spec, std::size_t max_seeds = 1'000'000);
/// "I/N" with 0 <= I < N, or 1-based "I/N" is not accepted: shards count from 0.
[[nodiscard]] std::pair<int, int> parse_shard(const std::string& spec);

/// Runs this shard's seeds, in seed-list order in the result whatever the thread count.
[[nodiscard]] std::vector<SweepRun> run_sweep(const SweepSettings& s);

/// One JSON object per run (a line of the sweep's output), and its reader for merge: throws
/// InputError naming source and line for anything else.
[[nodiscard]] std::string to_json_line(const SweepRun& r);
[[nodiscard]] SweepRun parse_json_line(const std::string& line, const std::string& source, int lineno);
/// Whether a line is a summary line (merge skips them).
[[nodiscard]] bool is_summary_line(const std::string& line);

/// Head to head (issue 13): seed k races on LVMS (even k) or the road course (odd k) against
/// 1-3 cars, one per lane (the first on the ego's line), 60-150 m ahead and 40-150 m apart, at
/// 0.70-0.95 of the centreline's speed, with passing allowed in 3 of 4 runs, on a plant drawn as
/// in the time-trial sweep. Perception and estimation are in the loop (kind h2h).
[[nodiscard]] sim::Scenario h2h_sweep_scenario(std::uint64_t seed, const PlantRanges& ranges);

struct H2hRun {
  std::uint64_t seed = 0;
  std::string scenario;
  int opponents = 0;
  bool attack = false;
  double min_speed_scale = 1.0;  ///< of the slowest car
  std::string status;
  int collisions = 0, track_limit_violations = 0, passes = 0;
  double laps_at_first_pass = -1.0;  ///< of the ego's own travel; -1 without a pass
  double min_clearance_m = 0.0;      ///< lateral, edge to edge, while under 10 m apart; +inf: never alongside
  double time_behind_s = 0.0;        ///< behind a car below the line's speed
  sim::PlantOverrides plant{};       ///< drawn for the seed, as the time trials' (draw_plant)
};
/// The head-to-head sweep of target "h2h" (settings as run_sweep's).
[[nodiscard]] std::vector<H2hRun> run_h2h_sweep(const SweepSettings& s);
[[nodiscard]] std::string to_json_line(const H2hRun& r);
/// Collisions, violations, passes completed within 2 laps of those allowed, clearances, time behind.
[[nodiscard]] std::string summary_json(const std::vector<H2hRun>& runs);

/// The summary line: runs, failures, violations, spins, the worst |CTE| and the lap-ratio
/// distribution (min, median, 90th percentile, max over the runs with a flying lap).
[[nodiscard]] std::string summary_json(const std::vector<SweepRun>& runs);

/// run(i) for i in [0, n) on `threads` workers (the caller's thread is one of them); the first
/// exception stops the rest and is rethrown here. Sweeps and ars-tune's seeds use it.
template <class Fn>
void parallel_runs(std::size_t n, int threads, const Fn& run) {
  std::atomic<std::size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  const auto work = [&]() {
    for (std::size_t i = next++; i < n; i = next++) {
      try {
        run(i);
      } catch (...) {
        const std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        next = n;
      }
    }
  };
  std::vector<std::thread> pool;
  const int n_threads = static_cast<int>(std::min<std::size_t>(static_cast<std::size_t>(threads), std::max<std::size_t>(n, 1)));
  for (int t = 1; t < n_threads; ++t) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace ars::apps
