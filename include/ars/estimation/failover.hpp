#pragma once
/// @file failover.hpp
/// The paper's GNSS safety state machine (ARS2): NovAtel-Top is primary; NovAtel-Side takes over
/// when Top has had no valid fix for 0.5 s; Top returns once it has been valid again for a hold
/// time. After every switch the new source's std devs are inflated and ramped back over a blend
/// time, so the filter walks to the new receiver instead of jumping (with IMQ, the paper's
/// smoothing). Transitions are kept as events.
#include <algorithm>
#include <array>
#include <stdexcept>
#include <cstddef>

#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"

namespace ars::estimation {

enum class GnssSource { Top = 0, Side = 1, None = 2 };

[[nodiscard]] inline const char* to_string(GnssSource s) {
  switch (s) {
    case GnssSource::Top: return "top";
    case GnssSource::Side: return "side";
    case GnssSource::None: return "none";
  }
  return "unknown";
}

struct FailoverSettings {
  double takeover_after = 0.5;  ///< no valid primary fix for this long: switch [s] (paper)
  double return_hold = 1.0;     ///< the primary must be valid this long before it returns [s]
  double blend_time = 1.5;      ///< std-dev inflation ramps back to 1 over this [s]
  double inflation = 10.0;      ///< std-dev factor right after a switch [-]

  /// The range table, into rc (names prefixed by `prefix` where a larger struct holds this one).
  /// The state machine checked the lower bounds; the upper ones are assumed: a takeover after
  /// 1 ms .. 60 s of silence, hold and blend times up to 600 s, an inflation up to 1000.
  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    const auto n = [&](const char* f) { return prefix + f; };
    rc(n("takeover_after").c_str(), takeover_after, 1e-3, 60.0, "s")(n("return_hold").c_str(), return_hold, 0.0, 600.0, "s")(
        n("blend_time").c_str(), blend_time, 0.0, 600.0, "s")(n("inflation").c_str(), inflation, 1.0, 1e3);
  }
  /// Throws InputError naming every field outside its range.
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("FailoverSettings: " + rc.errors());
  }
};

struct FailoverEvent {
  double t = 0.0;  ///< [s]
  GnssSource from = GnssSource::Top, to = GnssSource::Top;
  const char* reason = "";
};

class GnssFailover {
 public:
  static constexpr std::size_t kMaxEvents = 64;

  explicit GnssFailover(const FailoverSettings& s = {}) : s_(s) { s.validate(); }

  /// Reports a fix of a receiver (valid: a usable solution with finite values).
  void report(GnssSource rx, double t, bool valid) {
    Rx& r = rx_[static_cast<std::size_t>(rx)];
    if (valid) {
      if (!r.ever || t - r.last_valid > s_.takeover_after) r.valid_since = t;
      r.last_valid = t;
      r.ever = true;
    }
  }

  /// Advances the state machine to time t (call at least at the fix rate).
  void tick(double t) {
    if (!started_) {  // the first call starts every receiver's clock: no loss before any fix
      started_ = true;
      t0_ = t;
    }
    const bool top_ok = ok(GnssSource::Top, t);
    const bool side_ok = ok(GnssSource::Side, t);
    const Rx& top = rx_[0];
    switch (active_) {
      case GnssSource::Top:
        if (!top_ok) switch_to(side_ok ? GnssSource::Side : GnssSource::None, t, "top_lost");
        break;
      case GnssSource::Side:
        if (top_ok && t - top.valid_since >= s_.return_hold) switch_to(GnssSource::Top, t, "top_back");
        else if (!side_ok) switch_to(GnssSource::None, t, "side_lost");
        break;
      case GnssSource::None:
        if (top_ok && t - top.valid_since >= s_.return_hold) switch_to(GnssSource::Top, t, "top_back");
        else if (side_ok) switch_to(GnssSource::Side, t, "side_takeover");
        break;
    }
  }

  /// The std-dev factor for a fix of rx at t: 0 when rx is not the active source, else >= 1.
  [[nodiscard]] double std_scale(GnssSource rx, double t) const {
    if (rx != active_) return 0.0;
    if (s_.blend_time <= 0.0 || !switched_) return 1.0;
    const double a = std::clamp((t - t_switch_) / s_.blend_time, 0.0, 1.0);
    return 1.0 + (s_.inflation - 1.0) * (1.0 - a);
  }

  [[nodiscard]] GnssSource active() const { return active_; }
  /// Every switch so far (keeps counting past the kMaxEvents stored ones).
  [[nodiscard]] std::size_t num_events() const { return n_events_; }
  /// Switch i of num_events(); the last kMaxEvents are kept (older ones throw std::out_of_range).
  [[nodiscard]] const FailoverEvent& event(std::size_t i) const {
    if (i >= n_events_ || i + kMaxEvents < n_events_) throw std::out_of_range("GnssFailover::event: not kept");
    return events_[i % kMaxEvents];
  }

 private:
  struct Rx {
    double last_valid = -1e300, valid_since = 0.0;
    bool ever = false;
  };
  [[nodiscard]] bool ok(GnssSource rx, double t) const {
    const Rx& r = rx_[static_cast<std::size_t>(rx)];
    return t - (r.ever ? r.last_valid : t0_) <= s_.takeover_after;
  }
  void switch_to(GnssSource to, double t, const char* why) {
    if (to == active_) return;
    events_[n_events_ % kMaxEvents] = {t, active_, to, why};  // a ring: the newest kMaxEvents
    ++n_events_;
    active_ = to;
    t_switch_ = t;
    switched_ = true;
  }

  FailoverSettings s_;
  std::array<Rx, 2> rx_{};
  GnssSource active_ = GnssSource::Top;
  double t_switch_ = 0.0, t0_ = 0.0;
  bool switched_ = false, started_ = false;
  std::array<FailoverEvent, kMaxEvents> events_{};
  std::size_t n_events_ = 0;
};

}  // namespace ars::estimation
