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
