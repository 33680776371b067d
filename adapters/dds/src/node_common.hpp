#pragma once
/// @file node_common.hpp
/// What every ars DDS node shares: its YAML config (every key checked against a range, unknown
/// keys refused by name), the once-a-second status line, and SIGINT/SIGTERM handling.
#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "ars/core/range_check.hpp"

namespace YAML {
class Node;
}

namespace ars::dds {

/// A bad config file or value: "file: key: what is wrong".
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A node's YAML config, read by dotted key ("topics.odometry"). Every getter states the
/// default and the range; finish() throws for keys no getter asked for (a typo is an error,
/// not a silently ignored setting).
class Config {
 public:
  /// An empty config (every value at its default).
  Config();
  /// Throws ConfigError when the file cannot be read or parsed, or is over 1 MiB.
  static Config load(const std::string& path);
  ~Config();
  Config(Config&&) noexcept;
  Config& operator=(Config&&) noexcept;

  [[nodiscard]] double number(const std::string& key, double def, double lo, double hi);
  /// A key that sets a library setting: the range is that setting's own, from its struct's
  /// table (ars::range_table), in the key's unit (`scale` key units per field unit).
  [[nodiscard]] double number(const std::string& key, double def, const RangeEntry& r, double scale = 1.0);
  [[nodiscard]] long long integer(const std::string& key, long long def, long long lo, long long hi);
  [[nodiscard]] bool flag(const std::string& key, bool def);
  [[nodiscard]] std::string text(const std::string& key, const std::string& def);
  /// A ROS topic name (checked as dds_topic_name does).
  [[nodiscard]] std::string topic(const std::string& key, const std::string& def);
  [[nodiscard]] bool has(const std::string& key) const;
  /// Throws ConfigError naming every key present in the file that no getter read.
  void finish() const;
  [[nodiscard]] const std::string& file() const { return file_; }

 private:
  [[nodiscard]] std::optional<YAML::Node> find(const std::string& key) const;
  [[nodiscard]] std::string where(const std::string& key) const;
  std::string file_ = "(defaults)";
  std::unique_ptr<YAML::Node> root_;
  std::set<std::string> leaves_;
  mutable std::set<std::string> used_;
};

/// The command line every node takes: --config FILE, --domain ID, and --scenario NAME where
/// `with_scenario`. Throws std::invalid_argument naming an unknown option, with the usage.
struct NodeArgs {
  std::string config;
  std::optional<int> domain;
  std::optional<std::string> scenario;
  /// The config file's contents (defaults when no --config).
  [[nodiscard]] Config load() const;
  /// --domain, else ROS_DOMAIN_ID, else 0.
  [[nodiscard]] int domain_id() const;
};
[[nodiscard]] NodeArgs parse_node_args(int argc, char** argv, const std::string& node, bool with_scenario);

/// A node's main: runs `run`, and turns any exception into "NAME: what" on stderr and exit 2.
int node_main(const char* name, int (*run)(int, char**), int argc, char** argv);

/// SIGINT and SIGTERM set a flag the nodes' loops poll (their waits time out every few ms).
void install_stop_handlers();
[[nodiscard]] bool stop_requested();

/// Per-stream counts, the latency of received samples (source timestamp to take, both on this
/// host's wall clock) and rejection reasons; line() is the once-a-second status line.
class NodeStats {
 public:
  explicit NodeStats(std::string node) : node_(std::move(node)) {}
  void received(const std::string& stream, std::int64_t source_ts_ns);
  void sent(const std::string& stream, std::uint64_t n = 1);
  void rejected(const std::string& reason, std::uint64_t n = 1);
  /// The status line when a second has passed since the last one (then resets the window).
  [[nodiscard]] bool due(std::chrono::steady_clock::time_point now) const;
  [[nodiscard]] std::string line(std::chrono::steady_clock::time_point now);
  /// Totals since start, for the exit summary (JSON object text).
  [[nodiscard]] std::string totals_json() const;
  [[nodiscard]] std::uint64_t total_rejected() const;

 private:
  struct Window {
    std::uint64_t n = 0, total = 0;
    std::vector<double> latency_us;
  };
  std::string node_;
  std::map<std::string, Window> rx_;
  std::map<std::string, std::uint64_t> tx_window_, tx_total_;
  std::map<std::string, std::uint64_t> rejected_;
  std::chrono::steady_clock::time_point last_ = std::chrono::steady_clock::now();
};

/// The nodes in a lock-step loop besides the bridge ("localization,perception,control" in the
/// SIL). Throws ConfigError naming an unknown node.
[[nodiscard]] std::vector<std::string> lockstep_nodes(Config& c);
[[nodiscard]] bool has_node(const std::vector<std::string>& nodes, const std::string& n);

/// Waits until `matched()` reaches `want` readers; throws DdsError naming the topic after
/// `timeout_s` (a peer is down, or its type or QoS does not match).
void wait_readers(const std::string& topic, const std::function<std::uint32_t()>& matched, std::uint32_t want, double timeout_s);

/// The same for a reader: waits until it has matched `want` writers.
void wait_writers(const std::string& topic, const std::function<std::uint32_t()>& matched, std::uint32_t want, double timeout_s);

/// Wall-clock now in ns since the epoch (the clock DDS source timestamps use).
[[nodiscard]] std::int64_t wall_ns();

}  // namespace ars::dds
