// Example: the minimum-curvature raceline (Heilmeier et al. 2020, ars/planning/min_curvature.hpp)
// of a track read from a racetrack-database CSV (ars/track/csv.hpp), with its speed profile.
//
//   example_raceline TRACK.csv
//
// TRACK.csv: x_m,y_m,w_tr_right_m,w_tr_left_m[,bank_rad] per centreline station, as in
// github.com/TUMFTM/racetrack-database. Prints the lap time, length and curvature of the raceline
// next to those of the centreline. Exits 1 on a physically wrong result: the QP failed, the
// curvature limit is broken, or the raceline is not both smoother and faster than the
// centreline it was optimised from. A missing or malformed file: "FILE:LINE: ..", exit 2.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <vector>

#include "ars/planning/min_curvature.hpp"
#include "ars/planning/speed_profile.hpp"
#include "ars/track/csv.hpp"

int main(int argc, char** argv) try {
  using namespace ars;
  if (argc != 2) {
    std::cerr << "usage: example_raceline TRACK.csv\n";
    return 2;
  }
  const track::Track trk = track::load_track_csv(argv[1]);

  // Settings: optimisation stations every 3 m, a 2 m car with 0.7 m margin a side, the
  // curvature limit of a 8.3 m turning radius; one QP on the centreline's linearisation.
  planning::MinCurvatureSettings st;
  st.step_opt = 3.0;
  st.width_opt = 3.4;
  st.kappa_max = 0.12;
  const planning::Raceline rl = planning::optimise_min_curvature(trk, st);
  if (rl.status == planning::MinCurvatureStatus::QpFailed) {
    std::printf("FAIL: the QP failed (%s)\n", optim::to_string(rl.qp_status));
    return 1;
  }

  // Speed profiles of the raceline and, for comparison, of the centreline, with TUM's default
  // vehicle (12 m/s^2 combined grip, drag, engine limit, 70 m/s).
  const planning::VelocityProfileSettings car = planning::tum_default_settings();
  const planning::SpeedProfile v_rl = planning::raceline_speed_profile(rl, car);
  std::vector<double> kappa_c, bank_c;
  double kappa_sq_c = 0.0;
  const double ds = trk.length() / std::ceil(trk.length() / st.step_out);
  for (double s = 0.0; s < trk.length() - 0.5 * ds; s += ds) {
    kappa_c.push_back(trk.curvature(s));
    bank_c.push_back(trk.bank(s));
    kappa_sq_c += kappa_c.back() * kappa_c.back() * ds;
  }
  const planning::SpeedProfile v_c = planning::compute_speed_profile(kappa_c, bank_c, trk.length(), car);

  std::printf("%s: %.0f m centreline, %zu optimisation stations, status %s\n", trk.name().c_str(), trk.length(),
              rl.s_ref.size(), planning::to_string(rl.status));
  std::printf("            length [m]  lap time [s]  sum kappa^2 ds [1/m]  max |kappa| [1/m]\n");
  std::printf("centreline  %10.1f  %12.3f  %20.5f  %17.4f\n", trk.length(), v_c.lap_time, kappa_sq_c,
              std::abs(*std::max_element(kappa_c.begin(), kappa_c.end(),
                                         [](double a, double b) { return std::abs(a) < std::abs(b); })));
  std::printf("raceline    %10.1f  %12.3f  %20.5f  %17.4f\n", rl.length, v_rl.lap_time, rl.kappa_sq_integral,
              rl.max_abs_kappa);

  const bool ok = std::isfinite(v_rl.lap_time) && v_rl.lap_time > 0.0 && rl.max_abs_kappa <= 1.05 * st.kappa_max &&
                  rl.kappa_sq_integral < kappa_sq_c && v_rl.lap_time < v_c.lap_time;
  if (!ok) std::printf("FAIL: the raceline is not a smoother, faster line within the curvature limit\n");
  return ok ? 0 : 1;
} catch (const std::exception& e) {
  std::cerr << "example_raceline: " << e.what() << "\n";
  return 2;
}
