// Forward-backward speed profile against closed-form limits.
#include <catch2/catch.hpp>

#include <cmath>

#include "ars/planning/speed_profile.hpp"

using namespace ars;

TEST_CASE("constant curvature: the steady-turn speed, with and without banking", "[planning][speed]") {
  const int n = 500;
  const double R = 200.0, L = 2 * kPi * R;
  planning::SpeedProfileSettings s;
  s.mu = 0.8;
  s.v_max = 200.0;
  const auto flat = planning::compute_speed_profile(std::vector<double>(n, 1.0 / R), std::vector<double>(n, 0.0), L, s);
  for (double v : flat.v) CHECK(v == Approx(std::sqrt(s.mu * kGravity * R)).epsilon(1e-12));
  // Banked toward the centre by phi (ISO roll < 0 on a left turn): v^2/R = g (mu cos + sin).
  const double phi = 20.0 * kPi / 180.0;
  const auto banked = planning::compute_speed_profile(std::vector<double>(n, 1.0 / R), std::vector<double>(n, -phi), L, s);
  const double v_b = std::sqrt(kGravity * R * (s.mu * std::cos(phi) + std::sin(phi)));
  CHECK(banked.v[17] == Approx(v_b).epsilon(1e-12));
  CHECK(banked.v[17] > flat.v[17] * 1.15);  // the bank is what lets the car go faster
  CHECK(flat.lap_time == Approx(L / flat.v[0]).epsilon(1e-12));
}

TEST_CASE("braking into a turn follows v^2 = v_turn^2 + 2 a d, also across the start line", "[planning][speed]") {
  // A straight loop with one tight turn placed across the seam (stations 0..9 and the last 10).
  const int n = 1000;
  const double ds = 1.0, L = n * ds, R = 30.0;
  std::vector<double> k(n, 0.0), bank(n, 0.0);
  for (int i = 0; i < 10; ++i) k[i] = k[n - 1 - i] = 1.0 / R;
  planning::SpeedProfileSettings s;
  s.mu = 1.0;
  s.ax_min = -5.0;  // below mu g: the constant limit governs
  s.ax_max = 3.0;
  s.v_max = 80.0;
  const auto p = planning::compute_speed_profile(k, bank, L, s);
  const double v_turn = std::sqrt(s.mu * kGravity * R);
  CHECK(p.v[0] == Approx(v_turn).epsilon(1e-12));
  // The turn's first station is n-10; the car must be at v_turn one station earlier (the friction
  // ellipse leaves no braking inside the turn), and d metres before that sqrt(vt^2 + 2 a d)
  // (the ellipse share is 1 on the straight). Exact at the stations.
  for (int d : {10, 50, 200}) {
    const double expected = std::min(s.v_max, std::sqrt(v_turn * v_turn + 2.0 * 5.0 * d));
    CHECK(p.v[n - 11 - d] == Approx(expected).epsilon(1e-9));
  }
  // Leaving the turn at station 10 (its last station is 9): accelerate at ax_max.
  for (int d : {10, 100}) {
    const double expected = std::sqrt(v_turn * v_turn + 2.0 * 3.0 * d);
    CHECK(p.v[10 + d] == Approx(expected).epsilon(1e-9));
  }
}

TEST_CASE("speed profile rejects bad input with a named error", "[planning][speed]") {
  planning::SpeedProfileSettings s;
  CHECK_THROWS_AS(planning::compute_speed_profile({0.0, 0.0}, {0.0, 0.0}, 10.0, s), InputError);
  CHECK_THROWS_AS(planning::compute_speed_profile(std::vector<double>(5, 0.0), std::vector<double>(4, 0.0), 10.0, s), InputError);
  s.ax_min = 1.0;
  CHECK_THROWS_WITH(planning::compute_speed_profile(std::vector<double>(5, 0.0), std::vector<double>(5, 0.0), 10.0, s),
                    Catch::Contains("ax_min"));
}

TEST_CASE("g-g-v combination: the diamond and the ellipse", "[planning][speed][ggv]") {
  planning::GgvDiagram g;
  g.exponent = 1.0;  // |ax|/ax_lim + |ay|/ay_lim <= 1
  CHECK(g.ax_share(6.0, 12.0) == Approx(0.5).epsilon(1e-12));
  CHECK(g.ax_share(12.0, 12.0) == Approx(0.0).margin(1e-12));
  CHECK(g.ax_share(0.0, 12.0) == Approx(1.0).epsilon(1e-12));
  g.exponent = 2.0;  // ellipse: sqrt(1 - r^2)
  CHECK(g.ax_share(6.0, 12.0) == Approx(std::sqrt(0.75)).epsilon(1e-12));
  CHECK(g.ax_share(20.0, 12.0) == 0.0);  // beyond the limit nothing is left, never NaN
}

TEST_CASE("engine and drag limit a straight: v^2(s) = a/c + (v0^2 - a/c) exp(-2 c s)", "[planning][speed][ggv]") {
  // On a long straight with a constant drive limit a and drag c v^2 the pass integrates
  // d(v^2)/ds = 2 (a - c v^2). Its explicit recurrence differs from the closed form by O(c ds),
  // about 1e-3 relative here, hence the tolerance.
  const int n = 4000;
  std::vector<double> k(n, 0.0), bank(n, 0.0);
  for (int i = 0; i < 5; ++i) k[i] = 1.0 / 20.0;  // a hairpin at the start
  planning::VelocityProfileSettings s;
  s.v_max = 200.0;
  s.drag_per_mass = 0.75 / 1200.0;
  s.ggv.ax_max = planning::SpeedTable::constant(50.0);   // tyres never the limit
  s.ggv.ax_brake = planning::SpeedTable::constant(1e3);  // braking is instant: no backward limit
  s.engine_ax = planning::SpeedTable::constant(4.0);
  s.ggv.ay_max = planning::SpeedTable::constant(12.0);
  const auto p = planning::compute_speed_profile(k, bank, n * 1.0, s);
  const double a = 4.0, c = s.drag_per_mass, v0 = p.v[5];
  for (int d : {100, 1000, 3000}) {
    const double v2 = a / c + (v0 * v0 - a / c) * std::exp(-2.0 * c * d);
    CHECK(p.v[5 + d] == Approx(std::sqrt(v2)).epsilon(2e-3));
  }
  CHECK(p.v[3500] < std::sqrt(a / c));  // never beyond the drag-limited top speed
}

TEST_CASE("TUM default vehicle: diamond g-g-v on a circle and its engine table", "[planning][speed][ggv]") {
  const auto s = planning::tum_default_settings();
  CHECK(s.engine_ax(30.0) == Approx(5.3));
  CHECK(s.engine_ax(50.0) == Approx(0.5 * (4.6 + 4.1)));
  CHECK(s.engine_ax(80.0) == Approx(1.5));
  // On a circle the tyres carry both v^2/R and the drag c v^2 inside the diamond:
  // v^2/R / 12 + c v^2 / 12 = 1, so v = sqrt(12 / (1/R + c)): 33.6 m/s at R = 100 m, not the
  // drag-free sqrt(12 R) = 34.6 m/s.
  const int n = 600;
  const double R = 100.0;
  const auto p = planning::compute_speed_profile(std::vector<double>(n, 1.0 / R), std::vector<double>(n, 0.0), 2 * kPi * R, s);
  const double v = std::sqrt(12.0 / (1.0 / R + s.drag_per_mass));
  // The forward pass converges geometrically onto this equilibrium from above; two laps of 600
  // stations leave it within 1e-6 relative.
  CHECK(p.v[123] == Approx(v).epsilon(1e-6));
  CHECK(p.lap_time == Approx(2 * kPi * R / v).epsilon(1e-6));
}

TEST_CASE("a vehicle's own g-g-v grows with downforce and its engine limit falls with speed", "[planning][speed][ggv]") {
  const auto p = model::av24();
  const auto s = planning::vehicle_settings(p, 0.8, 75.0);
  const double cl = 0.5 * p.rho_air * (p.cl_a_front + p.cl_a_rear) / p.mass;
  CHECK(s.ggv.ay_max(0.0) == Approx(0.8 * kGravity));
  CHECK(s.ggv.ay_max(60.0) == Approx(0.8 * (kGravity + cl * 3600.0)).epsilon(1e-9));
  // Constant power above the torque peak: the drive acceleration falls roughly as 1/v.
  CHECK(s.engine_ax(70.0) < s.engine_ax(35.0));
  // Near 473 hp at top speed: a_max v m ~ P eta within the torque map's shape (20%).
  CHECK(s.engine_ax(70.0) * 70.0 * p.mass == Approx(352.7e3 * p.powertrain.efficiency).epsilon(0.2));
}

TEST_CASE("side slip under braking: the braking into a corner meets the ellipse with |a| beta more side load",
          "[planning][speed][ggv]") {
  // A straight into a 150 m corner (entered along a 300 m clothoid) on a closed loop of 1 m stations. With brake_side_slip the
  // backward pass must put each braking station whose tyres carry side load on the ellipse
  //   (a / ax_brake)^2 + ((a_y + a beta) / ay_max)^2 = 1,  beta = b (a_y / ay_max) - l_r kappa,
  // checked here from the profile's own speeds (a = (v_i^2 - v_j^2) / (2 ds), no drag), and
  // every speed may only fall against the profile without the term.
  const int n = 3000;
  std::vector<double> k(n, 0.0), bank(n, 0.0);
  for (int i = 1800; i < 2100; ++i) k[i] = (i - 1800) / 300.0 / 150.0;  // a clothoid entry
  for (int i = 2100; i < 2600; ++i) k[i] = 1.0 / 150.0;
  planning::VelocityProfileSettings s;
  s.v_max = 90.0;
  s.ggv.ax_max = planning::SpeedTable::constant(8.0);
  s.ggv.ax_brake = planning::SpeedTable::constant(12.0);
  s.ggv.ay_max = planning::SpeedTable::constant(12.0);
  const auto plain = planning::compute_speed_profile(k, bank, n * 1.0, s);
  s.brake_side_slip = 0.1;
  s.rear_axle = 1.25;
  const auto slip = planning::compute_speed_profile(k, bank, n * 1.0, s);
  for (int i = 0; i < n; ++i) CHECK(slip.v[i] <= plain.v[i] + 1e-9);
  CHECK(slip.lap_time > plain.lap_time);
  int on_ellipse = 0;
  for (int i = 1800; i < 2100; ++i) {
    const double vi = slip.v[i], vj = slip.v[i + 1];
    const double a = (vi * vi - vj * vj) / 2.0;  // braking deceleration over the station [m/s^2]
    const double ay = vj * vj * k[i + 1];
    if (!(a > 1e-6 && ay > 1e-6)) continue;
    const double beta = std::max(0.0, 0.1 * std::min(1.0, ay / 12.0) - 1.25 * k[i + 1]);
    const double e = std::pow(a / 12.0, 2) + std::pow((ay + a * beta) / 12.0, 2);
    // The pass solves it by bisection to 1e-12 relative: the residual is rounding.
    CHECK(e == Approx(1.0).epsilon(1e-9));
    ++on_ellipse;
  }
  CHECK(on_ellipse > 10);
}
