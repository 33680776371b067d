#pragma once
/// @file range_check.hpp
/// Collects every out-of-range setting of a Settings struct into one message, so validate()
/// reports all of them at once, each with its field name, value and range.
#include <stdexcept>
#include <string>

namespace ars {

class RangeCheck {
 public:
  /// Records `name` = v when it is outside [lo, hi] (NaN is always outside); `unit` is appended.
  RangeCheck& operator()(const char* name, double v, double lo, double hi, const char* unit = "") {
    if (!(v >= lo && v <= hi)) {
      if (!errors_.empty()) errors_ += "; ";
      errors_ += std::string(name) + " = " + std::to_string(v) + " is outside [" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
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
  /// Throws std::invalid_argument("<what>: <every failure>") when anything was recorded.
  void throw_if_any(const char* what) const {
    if (!errors_.empty()) throw std::invalid_argument(std::string(what) + ": " + errors_);
  }

 private:
  std::string errors_;
};

}  // namespace ars
