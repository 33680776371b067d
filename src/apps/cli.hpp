#pragma once
/// Minimal command-line helpers for the ars tools: every bad argument is an error naming it.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace ars::apps {

/// s as a whole finite number, or nothing (no partial parse, no NaN or infinity).
[[nodiscard]] inline std::optional<double> parse_finite(const std::string& s) {
  std::size_t pos = 0;
  double d = 0.0;
  try {
    d = std::stod(s, &pos);
  } catch (const std::exception&) {
    return std::nullopt;
  }
  if (pos != s.size() || !std::isfinite(d)) return std::nullopt;
  return d;
}

/// One numeric command-line option: the range the tool accepts, for parsing, for the range page
/// (docs/ranges.md) and for the tests. Inclusive; `integer` asks for a whole number.
struct OptionSpec {
  const char* name;
  double lo, hi;
  const char* unit;
  const char* what;
  bool integer = false;
};

class Args {
 public:
  Args(int argc, char** argv) : v_(argv + 1, argv + argc) {}
  explicit Args(std::vector<std::string> v) : v_(std::move(v)) {}
  [[nodiscard]] bool empty() const { return i_ >= v_.size(); }
  [[nodiscard]] const std::string& peek() const { return v_.at(i_); }
  std::string next() { return v_.at(i_++); }
  /// The value after an option such as --laps; throws naming the option when it is missing.
  std::string value(const std::string& opt) {
    if (empty()) throw std::invalid_argument("option " + opt + " needs a value");
    if (peek().empty()) throw std::invalid_argument("option " + opt + " has an empty value");
    return next();
  }
  /// A positional argument (a track, a scenario): neither empty nor an option.
  std::string name(const std::string& what) {
    if (empty()) throw std::invalid_argument(what + " missing");
    const std::string s = next();
    if (s.empty()) throw std::invalid_argument(what + " is empty");
    if (s[0] == '-') throw std::invalid_argument(what + " missing before '" + s + "'");
    return s;
  }
  double number(const std::string& opt) {
    const std::string s = value(opt);
    const std::optional<double> d = parse_finite(s);
    if (!d) throw std::invalid_argument("option " + opt + ": '" + s + "' is not a number");
    return *d;
  }
  std::int64_t integer(const std::string& opt) {
    const double d = number(opt);
    if (!(std::abs(d) < 9.2e18) || d != std::floor(d)) throw std::invalid_argument("option " + opt + " needs an integer");
    return static_cast<std::int64_t>(d);
  }
  /// The value of option `o`, checked against its range: the error names the option, the value
  /// and the range.
  double number(const OptionSpec& o) {
    const double d = o.integer ? static_cast<double>(integer(o.name)) : number(o.name);
    if (!(d >= o.lo && d <= o.hi)) {
      char buf[160];
      std::snprintf(buf, sizeof buf, "option %s = %g is outside [%g, %g]%s%s", o.name, d, o.lo, o.hi, *o.unit ? " " : "", o.unit);
      throw std::invalid_argument(buf);
    }
    return d;
  }

 private:
  std::vector<std::string> v_;
  std::size_t i_ = 0;
};

}  // namespace ars::apps
