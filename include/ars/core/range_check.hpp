#pragma once
/// @file range_check.hpp
/// Collects every out-of-range setting of a Settings struct into one message, so validate()
/// reports all of them at once, each with its field name, value and range.
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <vector>

namespace ars {

/// One range a check() declared: what the generated range page lists.
struct RangeEntry {
  std::string name;
  double lo, hi;
  std::string unit;
};

class RangeCheck {
 public:
  RangeCheck() = default;
  /// Also records every range checked into *listing, whatever the value: a struct's check()
  /// run on its defaults lists its table (docs/ranges.md is generated that way).
  explicit RangeCheck(std::vector<RangeEntry>* listing) : listing_(listing) {}

  /// Records `name` = v when it is outside [lo, hi] (NaN is always outside); `unit` is appended.
  RangeCheck& operator()(const char* name, double v, double lo, double hi, const char* unit = "") {
    if (listing_ != nullptr) listing_->push_back({name, lo, hi, unit});
    if (!(v >= lo && v <= hi)) {
      if (!errors_.empty()) errors_ += "; ";
      errors_ += std::string(name) + " = " + num(v) + " is outside [" + num(lo) + ", " + num(hi) + "]";
      if (*unit) errors_ += std::string(" ") + unit;
    }
    return *this;
  }
  /// Records a failure that is not a range (a derived size over its limit, an inconsistency).
  RangeCheck& fail(const std::string& what) {
    if (!errors_.empty()) errors_ += "; ";
    errors_ += what;
    return *this;
  }
  [[nodiscard]] bool ok() const { return errors_.empty(); }
  /// Every failure recorded so far, "; "-separated (empty when ok()).
  [[nodiscard]] const std::string& errors() const { return errors_; }
  /// Throws std::invalid_argument("<what>: <every failure>") when anything was recorded.
  void throw_if_any(const char* what) const {
    if (!errors_.empty()) throw std::invalid_argument(std::string(what) + ": " + errors_);
  }

 private:
  /// Six decimals where that shows the value (std::to_string's format), else %g: 1e+300 is not
  /// written out in 301 digits, nor 1e-09 as 0.000000.
  static std::string num(double v) {
    const double a = std::abs(v);
    if (v == 0.0 || (a >= 1e-4 && a < 1e7) || !std::isfinite(v)) return std::to_string(v);
    char buf[32];
    std::snprintf(buf, sizeof buf, "%g", v);
    return buf;
  }

  std::string errors_;
  std::vector<RangeEntry>* listing_ = nullptr;
};

/// The range table of a Settings struct with a `check(RangeCheck&) const`: every entry it checks.
template <class Settings>
[[nodiscard]] std::vector<RangeEntry> range_table(const Settings& s) {
  std::vector<RangeEntry> out;
  RangeCheck rc(&out);
  s.check(rc);
  return out;
}

/// The entry `name` of a range table; a missing one is a programming error (std::logic_error).
[[nodiscard]] inline RangeEntry find_range(const std::vector<RangeEntry>& table, const std::string& name) {
  for (const RangeEntry& e : table)
    if (e.name == name) return e;
  throw std::logic_error("no range named '" + name + "'");
}

}  // namespace ars
