// Track geometry rule: no centreline or boundary crossings except declared bridges, no boundary
// that runs backwards (issue: every input bounded, rule 4). The grid search is checked against
// the O(n^2) pair loop; the track rules against figures built so the answer is known.
#include <catch2/catch.hpp>

#include <algorithm>
#include <random>
#include <sstream>
#include <tuple>

#include "ars/core/scalar.hpp"
#include "ars/track/crossings.hpp"
#include "ars/track/csv.hpp"
#include "test_support.hpp"

using ars::InputError;
using ars::kPi;
using ars::track::PolylineCrossing;
using ars::track::Station;
using ars::track::Track;
using Catch::Matchers::Contains;

namespace {

using Key = std::tuple<std::size_t, std::size_t, std::size_t, std::size_t>;

std::vector<Key> brute_force(const std::vector<const std::vector<Eigen::Vector2d>*>& pls) {
  std::vector<Key> out;
  for (std::size_t a = 0; a < pls.size(); ++a)
    for (std::size_t b = a; b < pls.size(); ++b) {
      const auto& P = *pls[a];
      const auto& Q = *pls[b];
      for (std::size_t i = 0; i < P.size(); ++i)
        for (std::size_t j = (a == b ? i + 1 : 0); j < Q.size(); ++j) {
          if (a == b && ars::track::detail::adjacent(i, j, P.size())) continue;
          if (ars::track::detail::segments_properly_cross(P[i], P[(i + 1) % P.size()], Q[j], Q[(j + 1) % Q.size()]))
            out.emplace_back(a, i, b, j);
        }
    }
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<Key> keys(const std::vector<PolylineCrossing>& hits) {
  std::vector<Key> out;
  for (const auto& h : hits) out.emplace_back(h.poly_a, h.seg_a, h.poly_b, h.seg_b);
  std::sort(out.begin(), out.end());
  return out;
}

/// A lemniscate-like figure eight: it crosses itself once, at the origin, at right angles.
std::vector<Station> figure_eight(double half_width) {
  std::vector<Station> st;
  for (int i = 0; i < 400; ++i) {
    const double a = 2 * kPi * i / 400;
    st.push_back({300 * std::sin(a), 150 * std::sin(2 * a), half_width, half_width, 0.0});
  }
  return st;
}

std::vector<Station> circle(double R, double w_right, double w_left, int n = 200) {
  std::vector<Station> st;
  for (int i = 0; i < n; ++i) {
    const double a = 2 * kPi * i / n;
    st.push_back({R * std::cos(a), R * std::sin(a), w_right, w_left, 0.0});
  }
  return st;
}

/// A stadium (two straights of length L joined by half circles of radius R), counter-clockwise.
std::vector<Station> stadium(double L, double R, double w_right, double w_left) {
  std::vector<Station> st;
  const double ds = 2.0;
  for (double x = 0; x < L; x += ds) st.push_back({x, -R, w_right, w_left, 0.0});
  for (double a = -kPi / 2; a < kPi / 2; a += ds / R) st.push_back({L + R * std::cos(a), R * std::sin(a), w_right, w_left, 0.0});
  for (double x = L; x > 0; x -= ds) st.push_back({x, R, w_right, w_left, 0.0});
  for (double a = kPi / 2; a < 1.5 * kPi; a += ds / R) st.push_back({R * std::cos(a), R * std::sin(a), w_right, w_left, 0.0});
  return st;
}

/// A square of side L + 2R with its corners rounded to radius R, counter-clockwise.
std::vector<Station> rounded_square(double L, double R, double w_right, double w_left) {
  std::vector<Station> st;
  const double ds = 2.0;
  Eigen::Vector2d p(0, 0), t(1, 0);
  for (int side = 0; side < 4; ++side) {
    for (double x = 0; x < L; x += ds) st.push_back({p.x() + x * t.x(), p.y() + x * t.y(), w_right, w_left, 0.0});
    p += L * t;
    const Eigen::Vector2d n(-t.y(), t.x()), c = p + R * n;
    for (double a = 0; a < kPi / 2; a += ds / R) {
      const Eigen::Vector2d q = c - R * (std::cos(a) * n) + R * std::sin(a) * t;
      st.push_back({q.x(), q.y(), w_right, w_left, 0.0});
    }
    p = c + R * t;
    t = n;
  }
  return st;
}

std::string message_of(const std::vector<Station>& st, ars::track::TrackOptions o = {}) {
  try {
    const Track t(st, "t", o);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("polyline_crossings finds what the O(n^2) pair loop finds", "[track][crossings]") {
  std::mt19937 rng(7);
  std::normal_distribution<double> step(0.0, 1.0);
  for (int trial = 0; trial < 20; ++trial) {
    std::vector<std::vector<Eigen::Vector2d>> pls(3);
    for (auto& pl : pls) {
      Eigen::Vector2d p(step(rng) * 5, step(rng) * 5);
      const int n = 30 + 10 * trial;
      for (int i = 0; i < n; ++i) {
        pl.push_back(p);
        p += Eigen::Vector2d(step(rng), step(rng));
      }
    }
    const std::vector<const std::vector<Eigen::Vector2d>*> ptrs{&pls[0], &pls[1], &pls[2]};
    const auto expected = brute_force(ptrs);
    INFO("trial " << trial << ", " << expected.size() << " crossings");
    CHECK(keys(ars::track::polyline_crossings(ptrs, 1u << 20)) == expected);
    if (expected.size() > 3) CHECK(ars::track::polyline_crossings(ptrs, 3).size() == 3);  // stops at the cap
  }
}

TEST_CASE("the crossing point lies on both segments", "[track][crossings]") {
  const std::vector<Eigen::Vector2d> a{{0, 0}, {10, 0}, {10, 10}, {0, 10}};   // a square
  const std::vector<Eigen::Vector2d> b{{5, -5}, {6, 20}, {-3, 20}};           // closed: two sides cross it
  const auto hits = ars::track::polyline_crossings({&a, &b});
  REQUIRE(hits.size() == 4);
  for (const auto& h : hits) {
    CHECK(h.poly_a == 0);
    CHECK(h.poly_b == 1);
    CHECK((h.seg_b == 0 || h.seg_b == 2));
    if (h.seg_b != 0) continue;
    // segment 0 -> 1 of b is the line x = 5 + (y + 5) / 25: at y = 0, x = 5.2; at y = 10, x = 5.6
    const double y = h.p.y();
    CHECK(h.p.x() == Approx(5.0 + (y + 5.0) / 25.0).margin(1e-12));
    CHECK((std::abs(y) < 1e-12 || std::abs(y - 10.0) < 1e-12));
  }
}

TEST_CASE("a figure eight is refused unless its crossing is declared", "[track][crossings]") {
  const std::string m = message_of(figure_eight(6.0));
  CHECK_THAT(m, Contains("the centreline crosses itself at (0.00, 0.00)"));
  CHECK_THAT(m, Contains("near station"));
  CHECK_THAT(m, Contains("# crossings: 1"));
  // The boundary crossings around the bridge belong to it.
  CHECK(message_of(figure_eight(6.0), {.crossings = 1}).empty());
  CHECK_THAT(message_of(figure_eight(6.0), {.crossings = 9}), Contains("the limit is 8"));
}

TEST_CASE("a boundary offset past the corner radius is refused", "[track][crossings]") {
  SECTION("a whole loop inverted: 90 m to the left of an 80 m circle (no crossing at all)") {
    const std::string m = message_of(circle(80.0, 5.0, 90.0));
    CHECK_THAT(m, Contains("the left boundary runs backwards"));
    CHECK_THAT(m, Contains("its width 90.0 m is over the corner's radius 80.0 m"));
  }
  SECTION("a clockwise circle puts the inside on the right") {
    auto st = circle(80.0, 90.0, 5.0);
    std::reverse(st.begin(), st.end());
    CHECK_THAT(message_of(st), Contains("the right boundary runs backwards"));
  }
  SECTION("a 20 m hairpin with 25 m to the inside: the inner edge turns back without crossing") {
    const std::string m = message_of(stadium(400.0, 20.0, 5.0, 25.0));
    CHECK_THAT(m, Contains("the left boundary runs backwards"));
    CHECK_THAT(m, Contains("near station"));
  }
  SECTION("the same hairpin at 15 m to the inside is a track") { CHECK(message_of(stadium(400.0, 20.0, 5.0, 15.0)).empty()); }
  SECTION("a 10 m right angle with 15 m to the inside: the inner edges of the straights cross") {
    const std::string m = message_of(rounded_square(200.0, 10.0, 5.0, 15.0));
    CHECK_THAT(m, Contains("the left boundary crosses itself"));
    CHECK_THAT(m, Contains("near station"));
    CHECK(message_of(rounded_square(200.0, 10.0, 5.0, 8.0)).empty());
  }
}

TEST_CASE("boundaries of two straights too close together overlap", "[track][crossings]") {
  // A stadium of radius 30 m: its straights are 60 m apart. 10 m to the inside on the half
  // circles folds nothing, but widening the inside to `w` along the middle of the straights
  // brings the two inner edges within reach of each other once w > 30 m.
  const auto widened = [](double w) {
    auto st = stadium(300.0, 30.0, 4.0, 10.0);
    for (Station& s : st)
      if (s.x > 100.0 && s.x < 200.0 && std::abs(std::abs(s.y) - 30.0) < 1e-9) s.w_left = w;
    return st;
  };
  const std::string m = message_of(widened(35.0));
  CHECK_THAT(m, Contains("the left boundary crosses itself"));
  CHECK_THAT(m, Contains("near station"));
  CHECK(message_of(widened(29.0)).empty());
}

TEST_CASE("a track file declares its bridges", "[track][crossings]") {
  std::ostringstream csv;
  csv << "# x_m,y_m,w_tr_right_m,w_tr_left_m\n";
  for (const Station& s : figure_eight(6.0)) csv << s.x << "," << s.y << "," << s.w_right << "," << s.w_left << "\n";
  const auto read = [](const std::string& text) {
    std::istringstream in(text);
    return ars::track::read_track_csv(in, "eight.csv", "eight");
  };
  CHECK_THROWS_WITH(read(csv.str()), Contains("eight.csv: track 'eight': the centreline crosses itself"));
  CHECK(read("# crossings: 1\n" + csv.str()).length() > 1000.0);
  CHECK_THROWS_AS(read("# crossings: one\n" + csv.str()), ars::ParseError);
  CHECK_THROWS_WITH(read("# crossings: one\n" + csv.str()), Contains("eight.csv:1: '# crossings:' needs a count"));
  CHECK_THROWS_WITH(read("# crossings: 9\n" + csv.str()), Contains("0..8"));
  CHECK_THROWS_WITH(read("# crossings: 1\n# crossings: 1\n" + csv.str()), Contains("eight.csv:2: '# crossings:' is given twice"));
  // Free-text comments that merely mention crossings are not declarations.
  CHECK_THROWS_WITH(read("# two crossings: none\n" + csv.str()), Contains("crosses itself"));
}

TEST_CASE("Suzuka's bridge is found where the circuit has it", "[track][crossings][data]") {
  ARS_REQUIRE_DATA("tracks/Suzuka.csv");
  const auto file = ars::test::shared_data_dir() / "tracks/Suzuka.csv";
  // Suzuka is the one figure eight of the set: the leg from Degner to the hairpin passes under
  // the one from Spoon to 130R, about 2.5 km and 4.9 km into the 5.8 km lap.
  try {
    (void)ars::track::load_track_csv(file);
    FAIL("Suzuka loaded without declaring its bridge");
  } catch (const InputError& e) {
    const std::string m = e.what();
    CHECK_THAT(m, Contains("the centreline crosses itself"));
    const auto at = m.find("s = ");
    REQUIRE(at != std::string::npos);
    const double s1 = std::stod(m.substr(at + 4));
    CHECK(s1 == Approx(2546.0).margin(20.0));
  }
  const Track t = ars::track::load_track_csv(file, {.crossings = 1});
  CHECK(t.length() == Approx(5803.0).margin(5.0));
}
