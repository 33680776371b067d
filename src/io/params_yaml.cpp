#include "ars/io/params_yaml.hpp"

#include <yaml-cpp/depthguard.h>
#include <yaml-cpp/yaml.h>

#include "ars/core/bounded_io.hpp"
#include "ars/core/range_check.hpp"
#include "ars/planning/speed_profile.hpp"

#include <cmath>
#include <fstream>
#include <algorithm>
#include <functional>
#include <map>
#include <set>
#include <sstream>
#include <vector>

namespace ars::io {

namespace {

/// One scalar field of a nested parameter struct, addressed by its dotted key.
struct Field {
  std::string key;
  double* value;
};

/// The field table of VehicleParams: the one place that names every key, for load and save.
std::vector<Field> fields(model::VehicleParams& p) {
  std::vector<Field> f{{"mass", &p.mass}, {"lf", &p.lf}, {"lr", &p.lr}, {"h_cog", &p.h_cog}, {"Iz", &p.Iz},
                       {"track_width", &p.track_width}, {"length", &p.length}, {"width", &p.width},
                       {"wheel_radius", &p.wheel_radius}, {"Iw_front", &p.Iw_front}, {"Iw_rear", &p.Iw_rear},
                       {"rho_air", &p.rho_air}, {"cd_a", &p.cd_a}, {"cl_a_front", &p.cl_a_front},
                       {"cl_a_rear", &p.cl_a_rear}, {"c_rr", &p.c_rr}, {"tau_load_transfer", &p.tau_load_transfer}};
  const std::pair<const char*, model::MagicFormula*> tyres[] = {{"tyre_lat_front", &p.tyre_lat_front},
                                                                {"tyre_lat_rear", &p.tyre_lat_rear},
                                                                {"tyre_lon_front", &p.tyre_lon_front},
                                                                {"tyre_lon_rear", &p.tyre_lon_rear}};
  for (const auto& [name, mf] : tyres) {
    const std::string n = name;
    f.insert(f.end(), {{n + ".B", &mf->B}, {n + ".C", &mf->C}, {n + ".D0", &mf->D0}, {n + ".E", &mf->E}, {n + ".Fz0", &mf->Fz0}});
  }
  auto& st = p.steering;
  f.insert(f.end(), {{"steering.tau", &st.tau}, {"steering.rate_max", &st.rate_max}, {"steering.dead_time", &st.dead_time},
                     {"steering.delta_max", &st.delta_max}, {"steering.ratio", &st.ratio}});
  auto& pt = p.powertrain;
  for (std::size_t i = 0; i < pt.torque_map.x.size(); ++i) {
    f.push_back({"powertrain.torque_map_rpm." + std::to_string(i), &pt.torque_map.x[i]});
    f.push_back({"powertrain.torque_map_nm." + std::to_string(i), &pt.torque_map.y[i]});
  }
  for (int i = 0; i < model::Powertrain::kNumGears; ++i)
    f.push_back({"powertrain.gear_ratios." + std::to_string(i), &pt.gear_ratios[i]});
  f.insert(f.end(), {{"powertrain.final_drive", &pt.final_drive}, {"powertrain.efficiency", &pt.efficiency},
                     {"powertrain.rpm_idle", &pt.rpm_idle}, {"powertrain.rpm_redline", &pt.rpm_redline},
                     {"powertrain.rpm_limiter_band", &pt.rpm_limiter_band},
                     {"powertrain.engine_inertia", &pt.engine_inertia},
                     {"powertrain.engine_brake_torque", &pt.engine_brake_torque},
                     {"brakes.torque_per_pa", &p.brakes.torque_per_pa}, {"brakes.bias_front", &p.brakes.bias_front},
                     {"brakes.pressure_max", &p.brakes.pressure_max}});
  return f;
}

/// Budget of the flattening walk (params_yaml.hpp says why).
constexpr int kMaxDepth = kYamlMaxDepth;
constexpr std::size_t kMaxNodes = kYamlMaxNodes;

/// Flattens a YAML document into dotted keys (sequence items get their index as the key part).
void flatten(const YAML::Node& n, const std::string& prefix, std::vector<std::pair<std::string, YAML::Node>>& out,
             const std::string& source, int depth, std::size_t& nodes) {
  if (++nodes > kMaxNodes)
    throw InputError(source + ": the document expands to more than " + std::to_string(kMaxNodes) +
                     " nodes (nested aliases?); refused");
  if (depth > kMaxDepth)
    throw InputError(source + ": key '" + prefix + "' is nested deeper than " + std::to_string(kMaxDepth) + " levels");
  if (n.IsMap()) {
    for (const auto& kv : n) {
      if (!kv.first.IsScalar())
        throw InputError(source + ": a key " + (prefix.empty() ? std::string("at the top level") : "under '" + prefix + "'") +
                         " is not a plain name (line " + std::to_string(kv.first.Mark().line + 1) + ")");
      const std::string key = prefix.empty() ? kv.first.as<std::string>() : prefix + "." + kv.first.as<std::string>();
      flatten(kv.second, key, out, source, depth + 1, nodes);
    }
  } else if (n.IsSequence()) {
    for (std::size_t i = 0; i < n.size(); ++i) flatten(n[i], prefix + "." + std::to_string(i), out, source, depth + 1, nodes);
  } else {
    out.emplace_back(prefix, n);
  }
}

void flatten(const YAML::Node& n, std::vector<std::pair<std::string, YAML::Node>>& out, const std::string& source) {
  std::size_t nodes = 0;
  flatten(n, "", out, source, 0, nodes);
}

YAML::Node parse(const std::string& text, const std::string& source) {
  try {
    return YAML::Load(text);
  } catch (const YAML::DeepRecursion& e) {
    // yaml-cpp's own guard against a parser stack overflow; its message says only "bad file".
    throw InputError(source + ": YAML nested deeper than " + std::to_string(e.depth() - 1) +
                     " levels at line " + std::to_string(e.mark.line + 1) + " (the limit for a key is " +
                     std::to_string(kYamlMaxDepth) + ")");
  } catch (const YAML::Exception& e) {
    throw InputError(source + ": YAML syntax error at line " + std::to_string(e.mark.line + 1) + ": " + e.msg);
  }
}

double as_number(const YAML::Node& n, const std::string& source, const std::string& key) {
  try {
    const double v = n.as<double>();
    if (!std::isfinite(v)) throw InputError(source + ": key '" + key + "' is not finite");
    return v;
  } catch (const YAML::Exception&) {
    throw InputError(source + ": key '" + key + "' is not a number (line " + std::to_string(n.Mark().line + 1) + ")");
  }
}

std::string read_file(const std::filesystem::path& file) {
  return read_bounded(file, "YAML file", kYamlFileLimits);
}

std::string fmt(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

}  // namespace

namespace {
// yaml-cpp throws its own exceptions from conversions the loaders do not foresee (a key that is
// a sequence, say): they leave as InputError naming the file and the line, never as YAML::*.
template <class F>
auto yaml_errors_as_input_errors(const std::string& source, F&& load) {
  try {
    return load();
  } catch (const YAML::Exception& e) {
    throw InputError(source + ": line " + std::to_string(e.mark.line + 1) + ": " + e.msg);
  }
}

model::VehicleParams parse_vehicle_params_unguarded(const std::string& yaml, const std::string& source) {
  const YAML::Node root = parse(yaml, source);
  if (!root.IsMap()) throw InputError(source + ": a vehicle file must be a YAML map");
  std::vector<std::pair<std::string, YAML::Node>> flat;
  flatten(root, flat, source);
  model::VehicleParams p = model::av24();
  auto table = fields(p);
  std::set<std::string> seen;
  for (const auto& entry : flat) {
    // Not a structured binding: clang 14 (the test build's compiler) cannot capture one in a lambda.
    const std::string& key = entry.first;
    const YAML::Node& node = entry.second;
    if (key == "name") {
      p.name = node.as<std::string>();
      seen.insert(key);
      continue;
    }
    auto it = std::find_if(table.begin(), table.end(), [&](const Field& f) { return f.key == key; });
    if (it == table.end()) throw InputError(source + ": unknown key '" + key + "' (line " + std::to_string(node.Mark().line + 1) + ")");
    *it->value = as_number(node, source, key);
    seen.insert(key);
  }
  for (const auto& f : table)
    if (!seen.count(f.key)) throw InputError(source + ": missing key '" + f.key + "'");
  try {
    p.validate();
  } catch (const InputError& e) {
    throw InputError(source + ": " + e.what());
  }
  return p;
}
}  // namespace

model::VehicleParams parse_vehicle_params(const std::string& yaml, const std::string& source) {
  return yaml_errors_as_input_errors(source, [&] { return parse_vehicle_params_unguarded(yaml, source); });
}

model::VehicleParams load_vehicle_params(const std::filesystem::path& file) {
  return parse_vehicle_params(read_file(file), file.string());
}

std::string format_vehicle_params(const model::VehicleParams& params) {
  model::VehicleParams p = params;
  YAML::Emitter out;
  out.SetDoublePrecision(17);  // round-trips every double exactly
  out << YAML::BeginMap << YAML::Key << "name" << YAML::Value << p.name;
  // Group the dotted keys back into nested maps and sequences (keys ending in an index).
  const auto table = fields(p);
  std::size_t i = 0;
  while (i < table.size()) {
    const std::string& key = table[i].key;
    const auto dot = key.find('.');
    if (dot == std::string::npos) {
      out << YAML::Key << key << YAML::Value << *table[i].value;
      ++i;
      continue;
    }
    const std::string group = key.substr(0, dot);
    out << YAML::Key << group << YAML::Value << YAML::BeginMap;
    std::vector<std::pair<std::string, std::vector<double>>> seqs;
    for (; i < table.size() && table[i].key.compare(0, dot + 1, group + ".") == 0; ++i) {
      std::string rest = table[i].key.substr(dot + 1);
      const auto d2 = rest.find('.');
      if (d2 == std::string::npos) {
        out << YAML::Key << rest << YAML::Value << *table[i].value;
      } else {
        const std::string seq = rest.substr(0, d2);
        auto it = std::find_if(seqs.begin(), seqs.end(), [&](const auto& s) { return s.first == seq; });
        if (it == seqs.end()) seqs.push_back({seq, {}}), it = seqs.end() - 1;
        it->second.push_back(*table[i].value);
      }
    }
    for (const auto& [name, vals] : seqs) out << YAML::Key << name << YAML::Value << YAML::Flow << vals;
    out << YAML::EndMap;
  }
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

void save_vehicle_params(const model::VehicleParams& p, const std::filesystem::path& file) {
  std::ofstream o(file);
  if (!o) throw InputError("cannot write " + file.string());
  o << format_vehicle_params(p);
  if (!o) throw InputError("error while writing " + file.string());
}

namespace {
sim::Scenario parse_scenario_unguarded(const std::string& yaml, const std::string& source) {
  const YAML::Node root = parse(yaml, source);
  if (!root.IsMap()) throw InputError(source + ": a scenario file must be a YAML map");
  sim::Scenario s;
  const auto line = [](const YAML::Node& n) { return " (line " + std::to_string(n.Mark().line + 1) + ")"; };
  const auto str = [&](const YAML::Node& n, const std::string& key) {
    if (!n.IsScalar()) throw InputError(source + ": key '" + key + "' must be a string" + line(n));
    return n.as<std::string>();
  };
  const auto integer = [&](const YAML::Node& n, const std::string& key, double lo, double hi) {
    const double v = as_number(n, source, key);
    if (v != std::floor(v) || v < lo || v > hi)
      throw InputError(source + ": key '" + key + "' must be an integer in [" + fmt(lo) + ", " + fmt(hi) + "]" + line(n));
    return v;
  };
  const std::map<std::string, std::function<void(const YAML::Node&, const std::string&)>> keys{
      {"name", [&](const YAML::Node& n, const std::string& k) { s.name = str(n, k); }},
      {"description", [&](const YAML::Node& n, const std::string& k) { s.description = str(n, k); }},
      {"kind", [&](const YAML::Node& n, const std::string& k) { s.kind = str(n, k); }},
      {"controller", [&](const YAML::Node& n, const std::string& k) { s.controller = str(n, k); }},
      {"estimator", [&](const YAML::Node& n, const std::string& k) {
         const std::string v = str(n, k);
         if (v != "true" && v != "false") throw InputError(source + ": key '" + k + "' must be true or false" + line(n));
         s.estimator = v == "true";
       }},
      {"params", [&](const YAML::Node& n, const std::string& k) {
         if (!n.IsMap()) throw InputError(source + ": key '" + k + "' must be a map of numbers" + line(n));
         for (const auto& kv : n) {
           const std::string pk = kv.first.as<std::string>();
           s.params[pk] = as_number(kv.second, source, k + "." + pk);
         }
       }},
      {"track", [&](const YAML::Node& n, const std::string& k) { s.track = str(n, k); }},
      {"line", [&](const YAML::Node& n, const std::string& k) { s.line = str(n, k); }},
      {"grip_margin", [&](const YAML::Node& n, const std::string& k) { s.grip_margin = as_number(n, source, k); }},
      {"plant", [&](const YAML::Node& n, const std::string& k) {
         if (!n.IsMap()) throw InputError(source + ": key '" + k + "' must be a map" + line(n));
         for (const auto& kv : n) {
           const std::string pk = kv.first.as<std::string>(), full = k + "." + pk;
           const double v = as_number(kv.second, source, full);
           if (pk == "tyre_peak_scale") s.plant.tyre_peak_scale = v;
           else if (pk == "mass_scale") s.plant.mass_scale = v;
           else if (pk == "cornering_stiffness_scale") s.plant.cornering_stiffness_scale = v;
           else if (pk == "extra_latency") s.plant.extra_latency = v;
           else if (pk == "steering_offset") s.plant.steering_offset = v;
           else
             throw InputError(source + ": unknown key '" + full + "' (known: tyre_peak_scale, mass_scale, "
                              "cornering_stiffness_scale, extra_latency, steering_offset)" + line(kv.first));
         }
       }},
      {"vehicle", [&](const YAML::Node& n, const std::string& k) { s.vehicle = str(n, k); }},
      {"laps", [&](const YAML::Node& n, const std::string& k) { s.laps = static_cast<int>(integer(n, k, 0, 1000)); }},
      {"seed", [&](const YAML::Node& n, const std::string& k) { s.seed = static_cast<std::uint64_t>(integer(n, k, 0, 9.0e15)); }},
      {"vmax_kph", [&](const YAML::Node& n, const std::string& k) { s.vmax_kph = as_number(n, source, k); }},
      {"start_speed_kph", [&](const YAML::Node& n, const std::string& k) { s.start_speed_kph = as_number(n, source, k); }},
      {"mu", [&](const YAML::Node& n, const std::string& k) { s.mu = as_number(n, source, k); }},
      {"ax_max", [&](const YAML::Node& n, const std::string& k) { s.ax_max = as_number(n, source, k); }},
      {"ax_min", [&](const YAML::Node& n, const std::string& k) { s.ax_min = as_number(n, source, k); }},
      {"t_max", [&](const YAML::Node& n, const std::string& k) { s.t_max = as_number(n, source, k); }},
      {"dt", [&](const YAML::Node& n, const std::string& k) { s.dt = as_number(n, source, k); }},
      {"control_rate_hz", [&](const YAML::Node& n, const std::string& k) { s.control_rate_hz = as_number(n, source, k); }},
      {"actuation_latency", [&](const YAML::Node& n, const std::string& k) { s.actuation_latency = as_number(n, source, k); }},
      {"opponents", [&](const YAML::Node& n, const std::string& k) {
         if (!n.IsSequence()) throw InputError(source + ": key '" + k + "' must be a list" + line(n));
         if (n.size() > sim::kMaxOpponents)
           throw InputError(source + ": key '" + k + "' lists " + std::to_string(n.size()) + " opponents; the limit is " +
                            std::to_string(sim::kMaxOpponents) + line(n));
         for (std::size_t i = 0; i < n.size(); ++i) {
           sim::OpponentSpec o;
           const std::string base = k + "." + std::to_string(i);
           if (!n[i].IsMap()) throw InputError(source + ": '" + base + "' must be a map" + line(n[i]));
           for (const auto& kv : n[i]) {
             const std::string ok = kv.first.as<std::string>(), full = base + "." + ok;
             if (ok == "name") o.name = str(kv.second, full);
             else if (ok == "s0") o.s0 = as_number(kv.second, source, full);
             else if (ok == "lateral_offset") o.lateral_offset = as_number(kv.second, source, full);
             else if (ok == "speed_scale") o.speed_scale = as_number(kv.second, source, full);
             else if (ok == "length") o.length = as_number(kv.second, source, full);
             else if (ok == "width") o.width = as_number(kv.second, source, full);
             else throw InputError(source + ": unknown key '" + full + "'" + line(kv.first));
           }
           RangeCheck rc;
           sim::check_opponent(o, base, rc);
           if (!rc.ok()) throw InputError(source + ": " + rc.errors() + line(n[i]));
           s.opponents.push_back(o);
         }
       }}};
  for (const auto& kv : root) {
    const std::string key = kv.first.as<std::string>();
    const auto it = keys.find(key);
    if (it == keys.end()) throw InputError(source + ": unknown key '" + key + "'" + line(kv.first));
    it->second(kv.second, key);
  }
  if (s.name.empty()) throw InputError(source + ": missing key 'name'");
  // Every numeric key's range, named with the file (sim::check_scenario holds the table): a
  // friction ratio of 100 or a 1e9 s latency is refused.
  RangeCheck rc;
  sim::check_scenario(s, rc);
  if (!rc.ok()) throw InputError(source + ": " + rc.errors());
  return s;
}
}  // namespace

sim::Scenario parse_scenario(const std::string& yaml, const std::string& source) {
  return yaml_errors_as_input_errors(source, [&] { return parse_scenario_unguarded(yaml, source); });
}

sim::Scenario load_scenario(const std::filesystem::path& file) { return parse_scenario(read_file(file), file.string()); }

}  // namespace ars::io
