// ars-tune's job file, closed-loop objective and result file (tune_app.hpp, docs/tune.md).
#include "tune_app.hpp"

#include <yaml-cpp/depthguard.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <exception>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>

#include "ars/core/bounded_io.hpp"
#include "ars/core/error.hpp"
#include "ars/io/params_yaml.hpp"
#include "scenario_runner.hpp"
#include "sweep.hpp"

namespace ars::tune_app {

namespace {

std::string fmt(double v, int digits = 9) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.*g", digits, v);
  return buf;
}

std::string at_line(const YAML::Node& n) { return " (line " + std::to_string(n.Mark().line + 1) + ")"; }

/// The YAML reader's checks, each naming the source and the dotted key.
class Reader {
 public:
  explicit Reader(std::string source) : source_(std::move(source)) {}

  [[noreturn]] void fail(const std::string& what) const { throw InputError(source_ + ": " + what); }

  std::string str(const YAML::Node& n, const std::string& key) const {
    if (!n.IsScalar()) fail("key '" + key + "' must be a string" + at_line(n));
    return n.as<std::string>();
  }
  double number(const YAML::Node& n, const std::string& key) const {
    if (!n.IsScalar()) fail("key '" + key + "' must be a number" + at_line(n));
    double v = 0.0;
    try {
      v = n.as<double>();
    } catch (const YAML::Exception&) {
      fail("key '" + key + "' is not a number" + at_line(n));
    }
    if (!std::isfinite(v)) fail("key '" + key + "' is not finite" + at_line(n));
    return v;
  }
  double integer(const YAML::Node& n, const std::string& key, double lo, double hi) const {
    const double v = number(n, key);
    if (v != std::floor(v) || v < lo || v > hi)
      fail("key '" + key + "' = " + fmt(v) + " must be an integer in [" + fmt(lo) + ", " + fmt(hi) + "]" + at_line(n));
    return v;
  }
  void map(const YAML::Node& n, const std::string& key) const {
    if (!n.IsMap()) fail("key '" + key + "' must be a map" + at_line(n));
  }
  /// The keys of map n, each checked against `known`.
  void keys(const YAML::Node& n, const std::string& prefix, const std::vector<std::string>& known) const {
    for (const auto& kv : n) {
      if (!kv.first.IsScalar()) fail("a key under '" + prefix + "' is not a plain name" + at_line(kv.first));
      const std::string k = kv.first.as<std::string>();
      if (std::find(known.begin(), known.end(), k) == known.end()) {
        std::string names;
        for (const std::string& s : known) names += (names.empty() ? "" : ", ") + s;
        fail("unknown key '" + (prefix.empty() ? k : prefix + "." + k) + "'" + at_line(kv.first) + " (known: " + names + ")");
      }
    }
  }
  [[nodiscard]] const std::string& source() const { return source_; }

 private:
  std::string source_;
};

/// The knob table of the scenario's kind (its module's params).
const std::vector<sim::ParamSpec>& kind_params(const sim::Scenario& sc) {
  for (const apps::ScenarioModule& m : apps::all_modules())
    if (m.kind == sc.kind) return m.params;
  throw InputError("scenario '" + sc.name + "': unknown kind '" + sc.kind + "'");
}

const char* type_name(sim::ParamSpec::Type t) {
  switch (t) {
    case sim::ParamSpec::Type::Real: return "real";
    case sim::ParamSpec::Type::Integer: return "count";
    case sim::ParamSpec::Type::Flag: return "flag";
  }
  return "?";
}

TuneJob parse_unguarded(const std::string& yaml, const std::string& source) {
  const Reader rd(source);
  YAML::Node root;
  try {
    root = YAML::Load(yaml);
  } catch (const YAML::DeepRecursion& e) {
    rd.fail("YAML nested too deep at line " + std::to_string(e.mark.line + 1));
  } catch (const YAML::Exception& e) {
    rd.fail("YAML syntax error at line " + std::to_string(e.mark.line + 1) + ": " + e.msg);
  }
  if (!root.IsMap()) rd.fail("a tune file must be a YAML map");
  rd.keys(root, "", {"scenario", "seeds", "algorithm", "max_evaluations", "xtol_rel", "ftol_abs", "initial_step_share",
                     "lap", "objective", "parameters"});
  TuneJob job;
  job.source = source;
  if (!root["scenario"]) rd.fail("missing key 'scenario' (a built-in scenario's name or a scenario YAML file)");
  job.scenario = rd.str(root["scenario"], "scenario");
  if (job.scenario.empty()) rd.fail("key 'scenario' is empty");

  if (const YAML::Node n = root["seeds"]) {
    job.seeds.clear();
    if (n.IsSequence()) {
      if (n.size() == 0 || n.size() > kMaxSeeds)
        rd.fail("key 'seeds' lists " + std::to_string(n.size()) + " seeds; 1 to " + std::to_string(kMaxSeeds) + " are allowed" + at_line(n));
      for (std::size_t i = 0; i < n.size(); ++i)
        job.seeds.push_back(static_cast<std::uint64_t>(rd.integer(n[i], "seeds." + std::to_string(i), 0.0, 9e15)));
    } else {
      const std::string spec = rd.str(n, "seeds");
      try {
        job.seeds = apps::parse_seeds(spec, kMaxSeeds);
      } catch (const std::exception& e) {
        std::string what = e.what();
        if (what.rfind("--seeds: ", 0) == 0) what.erase(0, 9);  // its message names ars-sim's option
        rd.fail("key 'seeds': " + what + at_line(n));
      }
    }
  }
  if (const YAML::Node n = root["algorithm"]) {
    const std::string a = rd.str(n, "algorithm");
    if (a == "bobyqa") job.settings.algorithm = optim::TuneSettings::Algorithm::Bobyqa;
    else if (a == "sbplx") job.settings.algorithm = optim::TuneSettings::Algorithm::Sbplx;
    else rd.fail("key 'algorithm' = '" + a + "' is not bobyqa or sbplx" + at_line(n));
  }
  if (const YAML::Node n = root["max_evaluations"])
    job.settings.max_evaluations = static_cast<int>(rd.integer(n, "max_evaluations", 1.0, 100000.0));
  if (const YAML::Node n = root["xtol_rel"]) job.settings.xtol_rel = rd.number(n, "xtol_rel");
  if (const YAML::Node n = root["ftol_abs"]) job.settings.ftol_abs = rd.number(n, "ftol_abs");
  if (const YAML::Node n = root["initial_step_share"]) job.settings.initial_step_share = rd.number(n, "initial_step_share");
  if (const YAML::Node n = root["lap"]) {
    const std::string l = rd.str(n, "lap");
    if (l == "best") job.lap = LapFigure::Best;
    else if (l == "mean") job.lap = LapFigure::Mean;
    else if (l == "last") job.lap = LapFigure::Last;
    else rd.fail("key 'lap' = '" + l + "' is not best, mean or last" + at_line(n));
  }
  if (const YAML::Node n = root["objective"]) {
    rd.map(n, "objective");
    ObjectiveWeights& w = job.objective;
    const std::vector<std::pair<std::string, double*>> weights{
        {"lap_time", &w.lap_time},   {"track_limit_violation", &w.track_limit_violation},
        {"collision", &w.collision}, {"cte_rms", &w.cte_rms},
        {"cte_max", &w.cte_max},     {"steer_rate_rms", &w.steer_rate_rms},
        {"no_finish", &w.no_finish}};
    std::vector<std::string> names;
    for (const auto& p : weights) names.push_back(p.first);
    rd.keys(n, "objective", names);
    for (const auto& [name, value] : weights)
      if (const YAML::Node v = n[name]) *value = rd.number(v, "objective." + name);
  }
  {
    RangeCheck rc;
    job.settings.check(rc);
    job.objective.check(rc);
    if (!rc.ok()) rd.fail(rc.errors());
  }

  // The scenario and its kind's knobs.
  sim::Scenario sc;
  try {
    sc = apps::find_scenario(job.scenario);
  } catch (const std::exception& e) {
    rd.fail("scenario: " + std::string(e.what()));
  }
  const std::vector<sim::ParamSpec>& specs = kind_params(sc);
  const YAML::Node params = root["parameters"];
  if (!params) rd.fail("missing key 'parameters' (the knobs to tune, each {min, max, initial})");
  rd.map(params, "parameters");
  if (params.size() == 0) rd.fail("key 'parameters' is empty" + at_line(params));
  if (params.size() > optim::kTuneMaxParameters)
    rd.fail("key 'parameters' lists " + std::to_string(params.size()) + " knobs; the limit is " +
            std::to_string(optim::kTuneMaxParameters) + at_line(params));
  std::string real_knobs;
  for (const sim::ParamSpec& s : specs)
    if (s.type == sim::ParamSpec::Type::Real) real_knobs += (real_knobs.empty() ? "" : ", ") + std::string(s.name);
  std::set<std::string> seen;
  for (const auto& kv : params) {
    if (!kv.first.IsScalar()) rd.fail("a key under 'parameters' is not a plain name" + at_line(kv.first));
    const std::string name = kv.first.as<std::string>(), key = "parameters." + name;
    if (!seen.insert(name).second) rd.fail("key '" + key + "' is given twice" + at_line(kv.first));
    const auto spec = std::find_if(specs.begin(), specs.end(), [&](const sim::ParamSpec& s) { return name == s.name; });
    if (spec == specs.end())
      rd.fail("unknown knob '" + key + "' for scenario '" + sc.name + "' of kind '" + sc.kind + "'" + at_line(kv.first) +
              " (its real-valued knobs: " + (real_knobs.empty() ? "none" : real_knobs) + ")");
    if (spec->type != sim::ParamSpec::Type::Real)
      rd.fail("knob '" + key + "' is a " + type_name(spec->type) + ", not a real number: ars-tune tunes real-valued knobs only" +
              at_line(kv.first));
    const YAML::Node& box = kv.second;
    rd.map(box, key);
    rd.keys(box, key, {"min", "max", "initial"});
    if (!box["min"]) rd.fail("missing key '" + key + ".min'" + at_line(box));
    if (!box["max"]) rd.fail("missing key '" + key + ".max'" + at_line(box));
    optim::TuneParameter p;
    p.name = name;
    p.lower = rd.number(box["min"], key + ".min");
    p.upper = rd.number(box["max"], key + ".max");
    const std::string unit = *spec->unit ? std::string(" ") + spec->unit : "";
    const std::string range = "[" + fmt(spec->lo) + ", " + fmt(spec->hi) + "]" + unit;
    if (!(p.lower < p.upper))
      rd.fail("'" + key + "': min = " + fmt(p.lower) + " is not below max = " + fmt(p.upper) + at_line(box));
    if (p.lower < spec->lo || p.upper > spec->hi)
      rd.fail("'" + key + "': [" + fmt(p.lower) + ", " + fmt(p.upper) + "] leaves the knob's range " + range + at_line(box));
    if (const YAML::Node init = box["initial"]) {
      p.initial = rd.number(init, key + ".initial");
    } else if (const auto it = sc.params.find(name); it != sc.params.end()) {
      p.initial = it->second;  // the scenario's own value
    } else {
      rd.fail("missing key '" + key + ".initial' (scenario '" + sc.name + "' does not set " + name + ")" + at_line(box));
    }
    if (!(p.initial >= p.lower && p.initial <= p.upper))
      rd.fail("'" + key + "': initial = " + fmt(p.initial) + " is outside [min, max] = [" + fmt(p.lower) + ", " +
              fmt(p.upper) + "]" + at_line(box));
    job.parameters.push_back(p);
  }
  return job;
}

/// One run's figures (the objective's terms, before the weights).
struct RunFigures {
  double lap = 0.0, violations = 0.0, collisions = 0.0, cte_rms = 0.0, cte_max = 0.0, steer_rate_rms = 0.0;
  bool finished = false;
};

RunFigures run_once(const sim::Scenario& sc, LapFigure lap) {
  const apps::RunResult r = apps::run_scenario(sc);
  const apps::Summary& s = r.summary;
  RunFigures f;
  const std::vector<double>& laps = s.lap_times_s;
  if (laps.empty()) {
    f.lap = sc.laps > 0 ? sc.t_max : 0.0;
  } else if (lap == LapFigure::Best) {
    f.lap = *std::min_element(laps.begin(), laps.end());
  } else if (lap == LapFigure::Last) {
    f.lap = laps.back();
  } else {
    double sum = 0.0;
    for (const double t : laps) sum += t;
    f.lap = sum / static_cast<double>(laps.size());
  }
  f.violations = s.track_limit_violations;
  f.collisions = s.collisions;
  double sq = 0.0, mx = 0.0;
  for (const double d : r.line_d) {
    sq += d * d;
    mx = std::max(mx, std::abs(d));  // (NaN propagates through the sum, not through max)
  }
  if (!r.line_d.empty()) f.cte_rms = std::sqrt(sq / static_cast<double>(r.line_d.size()));
  f.cte_max = std::isfinite(sq) ? mx : sq;
  if (r.log.rows() >= 2) {
    const std::vector<double> t = r.log.column("t"), delta = r.log.column("delta_cmd");
    double s2 = 0.0, dt_sum = 0.0;
    for (std::size_t i = 1; i < t.size(); ++i) {
      const double dt = t[i] - t[i - 1];
      if (!(dt > 0.0)) continue;
      const double rate = (delta[i] - delta[i - 1]) / dt;
      s2 += rate * rate * dt;
      dt_sum += dt;
    }
    if (dt_sum > 0.0) f.steer_rate_rms = std::sqrt(s2 / dt_sum);
  }
  f.finished = s.status == "completed" || (sc.laps == 0 && s.status == "time_limit");
  return f;
}

Figures evaluate_on(const sim::Scenario& base, const TuneJob& job, const std::vector<double>& x, int threads) {
  if (x.size() != job.parameters.size())
    throw std::invalid_argument("evaluate: " + std::to_string(x.size()) + " values for " +
                                std::to_string(job.parameters.size()) + " parameters");
  const std::size_t n = job.seeds.size();
  std::vector<RunFigures> runs(n);
  apps::parallel_runs(n, std::max(threads, 1), [&](std::size_t i) {
    sim::Scenario sc = base;
    sc.seed = job.seeds[i];
    for (std::size_t k = 0; k < x.size(); ++k) sc.params[job.parameters[k].name] = x[k];
    runs[i] = run_once(sc, job.lap);
  });

  Figures f;
  f.runs = static_cast<int>(n);
  for (const RunFigures& r : runs) {
    f.lap_time_s += r.lap;
    f.track_limit_violations += r.violations;
    f.collisions += r.collisions;
    f.cte_rms_m += r.cte_rms;
    f.cte_max_m += r.cte_max;
    f.steer_rate_rms += r.steer_rate_rms;
    f.not_finished += r.finished ? 0.0 : 1.0;
  }
  const double k = 1.0 / static_cast<double>(std::max<std::size_t>(n, 1));
  for (double* v : {&f.lap_time_s, &f.track_limit_violations, &f.collisions, &f.cte_rms_m, &f.cte_max_m,
                    &f.steer_rate_rms, &f.not_finished})
    *v *= k;
  const ObjectiveWeights& w = job.objective;
  // The mean of the runs' costs (the cost is linear in the figures).
  f.cost = w.lap_time * f.lap_time_s + w.track_limit_violation * f.track_limit_violations + w.collision * f.collisions +
           w.cte_rms * f.cte_rms_m + w.cte_max * f.cte_max_m + w.steer_rate_rms * f.steer_rate_rms +
           w.no_finish * f.not_finished;
  return f;
}

/// Printable on one comment line (a path with a newline in it, say).
std::string printable(std::string s) {
  for (char& c : s)
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) c = '?';
  return s;
}

std::string figures_row(const char* label, int evaluation, const Figures& f) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "#   %-6s %4d %12.6g %11.6g %10.4g %10.4g %10.4g %10.4g %14.6g %12.4g\n", label, evaluation,
                f.cost, f.lap_time_s, f.track_limit_violations, f.collisions, f.cte_rms_m, f.cte_max_m, f.steer_rate_rms,
                f.not_finished);
  return buf;
}

}  // namespace

TuneJob parse_tune_job(const std::string& yaml, const std::string& source) {
  try {
    return parse_unguarded(yaml, source);
  } catch (const YAML::Exception& e) {
    throw InputError(source + ": line " + std::to_string(e.mark.line + 1) + ": " + e.msg);
  }
}

TuneJob load_tune_job(const std::filesystem::path& file) {
  return parse_tune_job(read_bounded(file, "tune file", io::kYamlFileLimits), file.string());
}

Figures evaluate(const TuneJob& job, const std::vector<double>& x, int threads) {
  return evaluate_on(apps::find_scenario(job.scenario), job, x, threads);
}

TuneReport run_tune_job(const TuneJob& job, int threads, const Progress& progress) {
  const sim::Scenario base = apps::find_scenario(job.scenario);
  TuneReport rep;
  const auto objective = [&](const std::vector<double>& x) {
    rep.figures.push_back(evaluate_on(base, job, x, threads));
    if (progress) progress(rep.figures.size() - 1, x, rep.figures.back());
    return rep.figures.back().cost;
  };
  rep.result = optim::tune(objective, job.parameters, job.settings);
  return rep;
}

std::string format_evaluation(const TuneJob& job, std::size_t index, const std::vector<double>& x, const Figures& f) {
  std::string line = "eval " + std::to_string(index + 1) + " ";
  for (std::size_t i = 0; i < x.size() && i < job.parameters.size(); ++i)
    line += " " + job.parameters[i].name + "=" + fmt(x[i], 6);
  char buf[256];
  std::snprintf(buf, sizeof buf, "  cost %.6g  lap %.3f s  viol %g  coll %g  cte rms %.3f max %.3f m  steer %.4g rad/s  dnf %g",
                f.cost, f.lap_time_s, f.track_limit_violations, f.collisions, f.cte_rms_m, f.cte_max_m,
                f.steer_rate_rms, f.not_finished);
  return line + buf;
}

std::string format_result(const TuneJob& job, const TuneReport& report) {
  const optim::TuneResult& r = report.result;
  const sim::Scenario sc = apps::find_scenario(job.scenario);
  const auto fig = [&](int i) {
    return i >= 0 && static_cast<std::size_t>(i) < report.figures.size() ? report.figures[static_cast<std::size_t>(i)] : Figures{};
  };
  const Figures before = fig(0), after = fig(r.best_evaluation);
  std::ostringstream o;
  o << "# ars-tune result (docs/tune.md): the tuned knobs of scenario '" << printable(sc.name) << "' as a params overlay.\n"
    << "# Run with:  ars-sim run " << printable(job.scenario) << " --params THIS_FILE\n"
    << "# (its kind, params_overlay, is no scenario kind: ars-sim run refuses the file alone)\n#\n"
    << "# job: " << printable(job.source) << "; seeds:";
  for (std::size_t i = 0; i < job.seeds.size() && i < 20; ++i) o << " " << job.seeds[i];
  if (job.seeds.size() > 20) o << " ... (" << job.seeds.size() << " seeds)";
  o << "; lap figure: " << to_string(job.lap) << "\n"
    << "# algorithm: " << optim::to_string(job.settings.algorithm) << "; status: " << optim::to_string(r.status)
    << "; evaluations: " << r.evaluations << " of at most " << job.settings.max_evaluations << " ("
    << r.non_finite_evaluations << " non-finite); best: evaluation " << (r.best_evaluation + 1) << "\n";
  const ObjectiveWeights& w = job.objective;
  o << "# objective: lap_time " << fmt(w.lap_time) << ", track_limit_violation " << fmt(w.track_limit_violation)
    << ", collision " << fmt(w.collision) << ", cte_rms " << fmt(w.cte_rms) << ", cte_max " << fmt(w.cte_max)
    << ", steer_rate_rms " << fmt(w.steer_rate_rms) << ", no_finish " << fmt(w.no_finish) << "\n#\n"
    << "#          eval         cost  lap_time_s violations collisions  cte_rms_m  cte_max_m steer_rate_rms not_finished\n"
    << figures_row("before", 1, before) << figures_row("after", r.best_evaluation + 1, after) << "#\n"
    << "#   knob                       initial              tuned                min                max\n";
  for (std::size_t i = 0; i < job.parameters.size(); ++i) {
    const optim::TuneParameter& p = job.parameters[i];
    char buf[256];
    std::snprintf(buf, sizeof buf, "#   %-24s %-20s %-20s %-18s %s\n", p.name.c_str(), fmt(p.initial).c_str(),
                  fmt(i < r.x.size() ? r.x[i] : p.initial).c_str(), fmt(p.lower).c_str(), fmt(p.upper).c_str());
    o << buf;
  }
  YAML::Emitter out;
  out.SetDoublePrecision(17);  // the tuned values load back exactly
  out << YAML::BeginMap << YAML::Key << "name" << YAML::Value << sc.name << YAML::Key << "kind" << YAML::Value
      << "params_overlay" << YAML::Key << "description" << YAML::Value
      << "ars-tune: cost " + fmt(r.initial_cost, 6) + " -> " + fmt(r.cost, 6) + " in " + std::to_string(r.evaluations) +
             " evaluations (" + optim::to_string(job.settings.algorithm) + ", " + optim::to_string(r.status) + ")"
      << YAML::Key << "params" << YAML::Value << YAML::BeginMap;
  for (std::size_t i = 0; i < job.parameters.size() && i < r.x.size(); ++i)
    out << YAML::Key << job.parameters[i].name << YAML::Value << r.x[i];
  out << YAML::EndMap << YAML::EndMap;
  o << out.c_str() << "\n";
  return o.str();
}

}  // namespace ars::tune_app
