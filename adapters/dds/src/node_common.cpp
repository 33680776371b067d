#include "node_common.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <sstream>

#include "ars/core/bounded_io.hpp"
#include "ars/core/error.hpp"
#include "dds.hpp"

namespace ars::dds {

namespace {

/// The library's document budget (ars/core/bounded_io.hpp), as its YAML loaders use it.
constexpr int kMaxDepth = kMaxDocumentDepth;
constexpr std::size_t kMaxNodes = kMaxDocumentNodes;

void collect(const YAML::Node& n, const std::string& prefix, std::set<std::string>& out, const std::string& file,
             int depth, std::size_t& nodes) {
  if (++nodes > kMaxNodes)
    throw ConfigError(file + ": the document expands to more than " + std::to_string(kMaxNodes) + " nodes (nested aliases?)");
  if (depth > kMaxDepth) throw ConfigError(file + ": " + prefix + ": nested deeper than " + std::to_string(kMaxDepth) + " levels");
  if (n.IsMap()) {
    for (const auto& kv : n) {
      if (!kv.first.IsScalar()) throw ConfigError(file + ": a key under '" + prefix + "' is not a plain name");
      collect(kv.second, prefix.empty() ? kv.first.as<std::string>() : prefix + "." + kv.first.as<std::string>(), out, file,
              depth + 1, nodes);
    }
  } else if (!prefix.empty()) {
    out.insert(prefix);
  }
}

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) { g_stop.store(true); }

}  // namespace

Config::Config() : root_(std::make_unique<YAML::Node>(YAML::NodeType::Map)) {}
Config::~Config() = default;
Config::Config(Config&&) noexcept = default;
Config& Config::operator=(Config&&) noexcept = default;

Config Config::load(const std::string& path) {
  std::string text;
  try {
    text = read_bounded(path, "config file", FileLimits{1u << 20, 1 << 16});  // a regular file, at most 1 MiB
  } catch (const InputError& e) {
    throw ConfigError(e.what());
  }
  Config c;
  c.file_ = path;
  try {
    *c.root_ = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(path + ": " + e.what());
  }
  if (c.root_->IsNull()) *c.root_ = YAML::Node(YAML::NodeType::Map);
  if (!c.root_->IsMap()) throw ConfigError(path + ": the top level must be a map of keys");
  std::size_t nodes = 0;
  collect(*c.root_, "", c.leaves_, path, 0, nodes);
  return c;
}

std::string Config::where(const std::string& key) const { return file_ + ": " + key; }

std::optional<YAML::Node> Config::find(const std::string& key) const {
  used_.insert(key);
  if (!leaves_.count(key)) return std::nullopt;
  // Node::operator= writes through to the tree and a non-const operator[] inserts: walk with
  // const lookups and reset().
  YAML::Node cur;
  cur.reset(*root_);
  std::size_t pos = 0;
  for (;;) {
    const std::size_t dot = key.find('.', pos);
    const YAML::Node& c = cur;
    const YAML::Node next = c[key.substr(pos, dot == std::string::npos ? std::string::npos : dot - pos)];
    cur.reset(next);
    if (dot == std::string::npos) return cur;
    pos = dot + 1;
  }
}

bool Config::has(const std::string& key) const { return leaves_.count(key) > 0; }

double Config::number(const std::string& key, double def, double lo, double hi) {
  return number(key, def, RangeEntry{key, lo, hi, ""});
}

double Config::number(const std::string& key, double def, const RangeEntry& r, double scale) {
  const std::optional<YAML::Node> n = find(key);
  double v = def;
  if (n) {
    try {
      v = n->as<double>();
    } catch (const YAML::Exception&) {
      throw ConfigError(where(key) + ": '" + n->as<std::string>("?") + "' is not a number");
    }
  }
  const double lo = r.lo * scale, hi = r.hi * scale;
  if (!std::isfinite(v) || v < lo || v > hi) {
    std::ostringstream os;
    os << where(key) << ": " << v << " is outside [" << lo << ", " << hi << "]" << (scale == 1.0 && !r.unit.empty() ? " " + r.unit : "");
    if (r.name != key) os << " (the range of " << r.name << ")";
    throw ConfigError(os.str());
  }
  return v;
}

long long Config::integer(const std::string& key, long long def, long long lo, long long hi) {
  const double v = number(key, static_cast<double>(def), static_cast<double>(lo), static_cast<double>(hi));
  if (v != std::floor(v)) throw ConfigError(where(key) + ": needs an integer");
  return static_cast<long long>(v);
}

bool Config::flag(const std::string& key, bool def) {
  const std::optional<YAML::Node> n = find(key);
  if (!n) return def;
  try {
    return n->as<bool>();
  } catch (const YAML::Exception&) {
    throw ConfigError(where(key) + ": '" + n->as<std::string>("?") + "' is not true or false");
  }
}

std::string Config::text(const std::string& key, const std::string& def) {
  const std::optional<YAML::Node> n = find(key);
  if (!n) return def;
  if (!n->IsScalar()) throw ConfigError(where(key) + ": needs a single value");
  const std::string s = n->as<std::string>();
  if (s.size() > 4096) throw ConfigError(where(key) + ": longer than 4096 characters");
  return s;
}

std::string Config::topic(const std::string& key, const std::string& def) {
  const std::string t = text(key, def);
  try {
    (void)dds_topic_name(t);
  } catch (const std::invalid_argument& e) {
    throw ConfigError(where(key) + ": " + e.what());
  }
  return t;
}

void Config::finish() const {
  std::string unknown;
  for (const auto& k : leaves_)
    if (!used_.count(k)) unknown += (unknown.empty() ? "" : ", ") + k;
  if (!unknown.empty()) throw ConfigError(file_ + ": unknown key(s): " + unknown);
}

NodeArgs parse_node_args(int argc, char** argv, const std::string& node, bool with_scenario) {
  NodeArgs out;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto value = [&]() -> std::string {
      if (i + 1 >= argc) throw std::invalid_argument("option " + a + " needs a value");
      return argv[++i];
    };
    if (a == "--config") {
      out.config = value();
    } else if (a == "--domain") {
      const std::string v = value();
      char* end = nullptr;
      const long d = std::strtol(v.c_str(), &end, 10);
      if (v.empty() || *end != '\0' || d < 0 || d > 232) throw std::invalid_argument("--domain '" + v + "' is not an integer in [0, 232]");
      out.domain = static_cast<int>(d);
    } else if (with_scenario && a == "--scenario") {
      out.scenario = value();
    } else {
      throw std::invalid_argument("unknown option '" + a + "' (" + node + " [--config FILE] [--domain ID]" +
                                  (with_scenario ? " [--scenario NAME]" : "") + ")");
    }
  }
  return out;
}

int node_main(const char* name, int (*run)(int, char**), int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: %s\n", name, e.what());
    return 2;
  }
}

Config NodeArgs::load() const { return config.empty() ? Config() : Config::load(config); }
int NodeArgs::domain_id() const { return domain ? *domain : domain_from_env(0); }

void install_stop_handlers() {
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

bool stop_requested() { return g_stop.load(); }

std::vector<std::string> lockstep_nodes(Config& c) {
  const std::string list = c.text("lockstep_nodes", "localization,perception,control");
  std::vector<std::string> out;
  std::stringstream ss(list);
  for (std::string n; std::getline(ss, n, ',');) {
    if (n != "localization" && n != "perception" && n != "control")
      throw ConfigError(c.file() + ": lockstep_nodes: '" + n + "' is not one of localization, perception, control");
    out.push_back(n);
  }
  return out;
}

bool has_node(const std::vector<std::string>& nodes, const std::string& n) {
  return std::find(nodes.begin(), nodes.end(), n) != nodes.end();
}

void wait_readers(const std::string& topic, const std::function<std::uint32_t()>& matched, std::uint32_t want, double timeout_s) {
  const auto timeout = std::chrono::milliseconds(static_cast<long long>(timeout_s * 1000.0));
  if (!wait_until([&] { return matched() >= want || stop_requested(); }, timeout) || stop_requested())
    throw DdsError("discovery: " + topic + " has " + std::to_string(matched()) + " of " + std::to_string(want) +
                   " readers after " + std::to_string(timeout_s) + " s (a peer is down, or its type or QoS does not match)");
}

void wait_writers(const std::string& topic, const std::function<std::uint32_t()>& matched, std::uint32_t want, double timeout_s) {
  const auto timeout = std::chrono::milliseconds(static_cast<long long>(timeout_s * 1000.0));
  if (!wait_until([&] { return matched() >= want || stop_requested(); }, timeout) || stop_requested())
    throw DdsError("discovery: " + topic + " has " + std::to_string(matched()) + " of " + std::to_string(want) +
                   " writers after " + std::to_string(timeout_s) + " s (a peer is down, or its type or QoS does not match)");
}

std::int64_t wall_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}

void NodeStats::received(const std::string& stream, std::int64_t source_ts_ns) {
  Window& w = rx_[stream];
  ++w.n;
  ++w.total;
  if (source_ts_ns > 0 && w.latency_us.size() < 100000) w.latency_us.push_back(static_cast<double>(wall_ns() - source_ts_ns) * 1e-3);
}

void NodeStats::sent(const std::string& stream, std::uint64_t n) {
  tx_window_[stream] += n;
  tx_total_[stream] += n;
}

void NodeStats::rejected(const std::string& reason, std::uint64_t n) {
  if (n) rejected_[reason] += n;
}

bool NodeStats::due(std::chrono::steady_clock::time_point now) const { return now - last_ >= std::chrono::seconds(1); }

std::string NodeStats::line(std::chrono::steady_clock::time_point now) {
  const double dt = std::chrono::duration<double>(now - last_).count();
  last_ = now;
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(1);
  os << node_ << ": rx";
  for (auto& entry : rx_) {
    const std::string& name = entry.first;
    Window& w = entry.second;  // not a structured binding: clang 14 cannot capture one
    os << ' ' << name << ' ' << static_cast<double>(w.n) / dt << "/s";
    if (!w.latency_us.empty()) {
      std::sort(w.latency_us.begin(), w.latency_us.end());
      const auto pct = [&](double p) { return w.latency_us[static_cast<std::size_t>(p * static_cast<double>(w.latency_us.size() - 1))]; };
      os << " (lat p50 " << pct(0.5) << " p99 " << pct(0.99) << " us)";
    }
    w.n = 0;
    w.latency_us.clear();
  }
  os << "; tx";
  for (auto& [name, n] : tx_window_) {
    os << ' ' << name << ' ' << static_cast<double>(n) / dt << "/s";
    n = 0;
  }
  os << "; rejected";
  if (rejected_.empty()) os << " 0";
  for (const auto& [reason, n] : rejected_) os << ' ' << reason << ' ' << n;
  return os.str();
}

std::string NodeStats::totals_json() const {
  std::ostringstream os;
  os << "{\"rx\":{";
  bool first = true;
  for (const auto& [name, w] : rx_) {
    os << (first ? "" : ",") << '"' << name << "\":" << w.total;
    first = false;
  }
  os << "},\"tx\":{";
  first = true;
  for (const auto& [name, n] : tx_total_) {
    os << (first ? "" : ",") << '"' << name << "\":" << n;
    first = false;
  }
  os << "},\"rejected\":{";
  first = true;
  for (const auto& [reason, n] : rejected_) {
    os << (first ? "" : ",") << '"' << reason << "\":" << n;
    first = false;
  }
  os << "}}";
  return os.str();
}

std::uint64_t NodeStats::total_rejected() const {
  std::uint64_t n = 0;
  for (const auto& kv : rejected_) n += kv.second;
  return n;
}

}  // namespace ars::dds
