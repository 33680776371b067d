// Example: the banking-aware lateral LMPC (ars/control/lmpc.hpp) steering the dynamic
// single-track model (ars/model/) round an embedded track (ars/track/embedded.hpp), one control
// step at a time.
//
//   example_lmpc_step [TRACK] [SPEED_MPS] [SECONDS]      defaults: ims 45 30
//
// Each 10 ms the car's foot point, cross-track and heading error come from the path segmenter
// (ars/control/path_segment.hpp, here on the centreline), the LMPC solves its 40-step QP and its
// first steering command goes to the model, integrated with RK4 at 1 ms; a proportional throttle
// in 4th gear holds the speed. Prints the cross-track error every 2 s. Exits 1 if the car
// leaves the track (|e_y| beyond the track edge) or a QP is not solved.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>

#include "ars/control/lmpc.hpp"
#include "ars/control/path_segment.hpp"
#include "ars/core/error.hpp"
#include "ars/model/dynamic_single_track.hpp"
#include "ars/model/integrators.hpp"
#include "ars/track/embedded.hpp"

namespace {
// Command-line argument i as a number, `fallback` when it is not given.
double number_arg(int argc, char** argv, int i, double fallback) {
  if (i >= argc) return fallback;
  char* end = nullptr;
  const double v = std::strtod(argv[i], &end);
  if (end == argv[i] || *end != '\0' || !std::isfinite(v))
    throw ars::InputError(std::string("argument ") + std::to_string(i) + ": not a number: '" + argv[i] + "'");
  return v;
}
}  // namespace

int main(int argc, char** argv) try {
  using namespace ars;
  using model::DynState;
  const std::string track_name = argc > 1 ? argv[1] : "ims";
  const double v_ref = number_arg(argc, argv, 2, 45.0);  // [m/s]
  const double t_end = number_arg(argc, argv, 3, 30.0);  // [s]
  if (!(v_ref > 5.0 && v_ref < 90.0) || !(t_end > 0.0)) throw InputError("need 5 < SPEED_MPS < 90, SECONDS > 0");
  const track::Track trk = track::embedded(track_name);
  const model::DynamicSingleTrack car(model::av24());
  const model::VehicleParams& p = car.params();

  // Settings: the LMPC's horizon (40 x 40 ms) and weights at their defaults; it is called every
  // 10 ms, the commands reach the actuator at once (no transport delay here), and it predicts
  // with the car's own steering limits and lag.
  control::LmpcSettings ls;
  ls.control_dt = 0.01;
  ls.delay = 0.0;
  ls.delta_max = p.steering.delta_max;
  ls.rate_max = p.steering.rate_max;
  ls.steer_tau = p.steering.tau;
  control::LateralMpc lmpc(p, ls);
  control::PathSegmenter segmenter(control::PathSegmentSettings{2.0, 0.0});
  control::PathSegment<16> seg;

  const double h = 1e-3;  // physics step [s]
  const int gear = 4;
  model::DynamicSingleTrack::State<double> x =
      car.rolling_state(trk.position(0.0).x(), trk.position(0.0).y(), trk.heading(0.0), v_ref);
  model::DynamicSingleTrack::Input<double> u = model::DynamicSingleTrack::Input<double>::Zero();
  double max_cte = 0.0, sum_cte2 = 0.0;
  long steps = 0;
  for (int tick = 0; tick * h < t_end; ++tick) {
    const double t = tick * h;
    const Eigen::Vector2d pos(x[DynState::X], x[DynState::Y]);
    if (tick % 10 == 0) {  // the 100 Hz control step
      segmenter.update(trk, pos, x[DynState::psi], seg);
      const double s = seg.s_foot, cte = seg.cross_track;
      if (cte > trk.width_left(s) || -cte > trk.width_right(s)) {
        std::printf("FAIL: left the track at t = %.2f s, s = %.0f m (cross-track error %.2f m)\n", t, s, cte);
        return 1;
      }
      const control::LmpcObservation obs{s, cte, seg.heading_error, x[DynState::vx], x[DynState::vy],
                                         x[DynState::r], x[DynState::delta]};
      const control::LmpcResult& r = lmpc.step(trk, obs, [v_ref](double) { return v_ref; });
      if (r.status != control::LmpcStatus::Optimal) {
        std::printf("FAIL: LMPC %s (QP %s) at t = %.2f s\n", control::to_string(r.status),
                    optim::to_string(r.qp_status), t);
        return 1;
      }
      u[model::DynInput::delta_cmd] = r.delta;
      u[model::DynInput::throttle] = std::clamp(0.25 + 0.5 * (v_ref - x[DynState::vx]), 0.0, 1.0);
      max_cte = std::max(max_cte, std::abs(cte));
      sum_cte2 += cte * cte;
      ++steps;
      if (tick % 2000 == 0)
        std::printf("t %5.1f s  s %7.1f m  v %5.1f m/s  cross-track %+6.3f m  heading error %+7.4f rad  steer %+7.4f rad\n",
                    t, s, x[DynState::vx], cte, seg.heading_error, r.delta);
    }
    const double s_road = seg.s_foot;
    const model::Road road{trk.bank(s_road), 0.0, 1.0, trk.heading(s_road)};
    x = model::Rk4::step(car, x, u, h, gear, road);
    if (!x.allFinite()) throw InputError("the model state became non-finite");
  }
  std::printf("%ld LMPC steps on %s at %.0f m/s: cross-track error max %.3f m, rms %.3f m\n", steps,
              trk.name().c_str(), v_ref, max_cte, std::sqrt(sum_cte2 / static_cast<double>(steps)));
  return 0;
} catch (const std::exception& e) {
  std::cerr << "example_lmpc_step: " << e.what() << "\n";
  return 2;
}
