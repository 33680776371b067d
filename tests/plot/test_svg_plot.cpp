#include "svg_plot.hpp"

#include <catch2/catch.hpp>

#include <clocale>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <utility>
#include <vector>

using ars::plot::Figure;
using ars::plot::Limits;

namespace {

using XY = std::pair<double, double>;

// The tests read the SVG back with this small parser instead of trusting the writer's internals.
std::string attr(const std::string& tag, const std::string& name) {
  const std::string key = " " + name + "=\"";
  const auto p = tag.find(key);
  if (p == std::string::npos) return {};
  const auto b = p + key.size();
  return tag.substr(b, tag.find('"', b) - b);
}

std::vector<std::string> tags(const std::string& svg, const std::string& name) {
  std::vector<std::string> out;
  for (auto p = svg.find("<" + name + " "); p != std::string::npos; p = svg.find("<" + name + " ", p + 1))
    out.push_back(svg.substr(p, svg.find('>', p) - p + 1));
  return out;
}

// Only the clipped data group, so legend markers do not count as data.
std::string data_part(const std::string& svg) {
  const auto b = svg.find("<g clip-path=\"url(#plot-clip)\">");
  const auto e = svg.find("<rect class=\"plot-area\"");
  REQUIRE(b != std::string::npos);
  REQUIRE(e != std::string::npos);
  return svg.substr(b, e - b);
}

std::vector<std::vector<XY>> polylines(const std::string& svg) {
  std::vector<std::vector<XY>> out;
  for (const std::string& t : tags(data_part(svg), "polyline")) {
    std::vector<XY> pts;
    const std::string p = attr(t, "points");
    const char* s = p.c_str();
    char* end = nullptr;
    while (*s) {
      const double x = std::strtod(s, &end);
      REQUIRE(*end == ',');
      const double y = std::strtod(end + 1, &end);
      pts.emplace_back(x, y);
      s = end;
      while (*s == ' ') ++s;
    }
    out.push_back(pts);
  }
  return out;
}

// Scatter markers: "Mx yh0" subpaths of the scatter paths.
std::vector<XY> markers(const std::string& svg) {
  std::vector<XY> out;
  for (const std::string& t : tags(data_part(svg), "path")) {
    if (attr(t, "class") != "scatter") continue;
    const std::string d = attr(t, "d");
    for (auto p = d.find('M'); p != std::string::npos; p = d.find('M', p + 1)) {
      char* end = nullptr;
      const double x = std::strtod(d.c_str() + p + 1, &end);
      const double y = std::strtod(end, &end);
      REQUIRE(std::string(end, 2) == "h0");
      out.emplace_back(x, y);
    }
  }
  return out;
}

struct Area {
  double x, y, w, h;
};

Area plot_area(const std::string& svg) {
  const auto t = tags(svg, "rect class=\"plot-area\"");
  REQUIRE(t.size() == 1);
  return {std::stod(attr(t[0], "x")), std::stod(attr(t[0], "y")), std::stod(attr(t[0], "width")),
          std::stod(attr(t[0], "height"))};
}

// Balanced start/end tags, ignoring the XML declaration: enough to catch writer bugs.
bool well_formed(const std::string& svg) {
  std::vector<std::string> stack;
  for (auto p = svg.find('<'); p != std::string::npos; p = svg.find('<', p + 1)) {
    const auto e = svg.find('>', p);
    if (e == std::string::npos) return false;
    const std::string t = svg.substr(p + 1, e - p - 1);
    if (t.find('<') != std::string::npos) return false;
    if (t[0] == '?') continue;
    const bool closing = t[0] == '/', empty = t.back() == '/';
    const std::string name = t.substr(closing, t.find_first_of(" />", closing) - closing);
    if (closing) {
      if (stack.empty() || stack.back() != name) return false;
      stack.pop_back();
    } else if (!empty) {
      stack.push_back(name);
    }
  }
  return stack.empty();
}

bool is_125(double step) {
  const double m = step / std::pow(10.0, std::floor(std::log10(step) + 1e-9));
  return std::abs(m - 1) < 1e-6 || std::abs(m - 2) < 1e-6 || std::abs(m - 5) < 1e-6;
}

}  // namespace

TEST_CASE("nice_ticks uses 1-2-5 steps that cover the range", "[plot]") {
  const std::vector<std::pair<Limits, int>> cases = {
      {{0, 1}, 5},       {{-3.7, 12.2}, 6},   {{0.0013, 0.0021}, 4}, {{1e5, 3.3e5}, 8},
      {{-1, -0.5}, 3},   {{-250, 250}, 10},   {{0, 100}, 2},         {{17.3, 17.4}, 7}};
  for (const auto& [r, n] : cases) {
    INFO("range " << r.lo << ".." << r.hi << " target " << n);
    const auto t = ars::plot::nice_ticks(r.lo, r.hi, n);
    REQUIRE(t.size() >= 2);
    CHECK(t.size() <= static_cast<std::size_t>(n) + 1);
    const double step = t[1] - t[0];
    CHECK(is_125(step));
    for (std::size_t i = 1; i < t.size(); ++i) CHECK(t[i] - t[i - 1] == Approx(step));
    const double tol = 1e-9 * step;
    CHECK(t.front() >= r.lo - tol);
    CHECK(t.back() <= r.hi + tol);
    CHECK(t.front() - r.lo < step);  // no room left for another tick at either end
    CHECK(r.hi - t.back() < step);
    for (double v : t) CHECK(std::abs(v / step - std::round(v / step)) < 1e-6);  // multiples of step
  }
  CHECK(ars::plot::nice_ticks(2, 2, 5) == std::vector<double>{2});
  CHECK(ars::plot::nice_ticks(std::nan(""), 1, 5).empty());
  CHECK(ars::plot::nice_ticks(0, std::numeric_limits<double>::infinity(), 5).empty());
}

TEST_CASE("fixed limits map data corners to the plot-area corners", "[plot]") {
  Figure fig;
  fig.xlim = Limits{0, 10};
  fig.ylim = Limits{-5, 5};
  fig.line({0, 10, 5}, {-5, 5, 0});
  const std::string svg = fig.to_svg();
  const Area a = plot_area(svg);
  const auto lines = polylines(svg);
  REQUIRE(lines.size() == 1);
  REQUIRE(lines[0].size() == 3);
  CHECK(lines[0][0].first == Approx(a.x).margin(0.01));  // (xmin, ymin): bottom left
  CHECK(lines[0][0].second == Approx(a.y + a.h).margin(0.01));
  CHECK(lines[0][1].first == Approx(a.x + a.w).margin(0.01));  // (xmax, ymax): top right
  CHECK(lines[0][1].second == Approx(a.y).margin(0.01));
  CHECK(lines[0][2].first == Approx(a.x + a.w / 2).margin(0.01));
  CHECK(lines[0][2].second == Approx(a.y + a.h / 2).margin(0.01));

  // Tick labels sit at the pixel of the value they print.
  const std::string ticks = svg.substr(svg.find("<g class=\"ticks\""));
  int x_labels = 0;
  for (const std::string& t : tags(ticks.substr(0, ticks.find("</g>")), "text")) {
    if (attr(t, "text-anchor") != "middle") continue;
    const auto b = ticks.find(t) + t.size();
    const double v = std::stod(ticks.substr(b, ticks.find('<', b) - b));
    CHECK(std::stod(attr(t, "x")) == Approx(a.x + v / 10 * a.w).margin(0.01));
    ++x_labels;
  }
  CHECK(x_labels >= 3);
  CHECK(svg.find(">10</text>") != std::string::npos);
  CHECK(svg.find(">-5</text>") != std::string::npos);

  fig.scatter({5, 50}, {0, 0});  // the second marker is far outside the fixed limits
  CHECK(markers(fig.to_svg()).size() == 1);
}

TEST_CASE("automatic limits keep all data inside the plot area", "[plot]") {
  Figure fig;
  fig.scatter({-20, 80, 30}, {1000, 1200, 1100});
  const std::string svg = fig.to_svg();
  const Area a = plot_area(svg);
  const auto c = markers(svg);
  REQUIRE(c.size() == 3);
  for (const auto& [x, y] : c) {
    CHECK(x > a.x);
    CHECK(x < a.x + a.w);
    CHECK(y > a.y);
    CHECK(y < a.y + a.h);
  }
  CHECK(c[0].first < c[2].first);  // larger x is further right, larger y is higher up
  CHECK(c[1].second < c[2].second);
  CHECK((c[0].first + c[1].first) / 2 == Approx(c[2].first).margin(0.01));  // linear
}

TEST_CASE("equal aspect uses one scale on both axes", "[plot]") {
  for (const auto& [xmax, ymax] : {XY{10, 10}, XY{100, 10}, XY{10, 100}}) {
    Figure fig;
    fig.equal_aspect = true;
    fig.scatter({0, xmax, 0}, {0, 0, ymax});
    const std::string svg = fig.to_svg();
    const auto c = markers(svg);
    REQUIRE(c.size() == 3);
    const double px_per_x = (c[1].first - c[0].first) / xmax;
    const double px_per_y = (c[0].second - c[2].second) / ymax;
    CHECK(px_per_x > 0);
    CHECK(px_per_x == Approx(px_per_y).epsilon(1e-3));
    const Area a = plot_area(svg);
    for (const auto& [x, y] : c) {
      CHECK(x >= a.x);
      CHECK(x <= a.x + a.w);
      CHECK(y >= a.y);
      CHECK(y <= a.y + a.h);
    }
  }
}

TEST_CASE("text is XML-escaped", "[plot]") {
  CHECK(ars::plot::xml_escape("a<b & \"c\" 'd'>") == "a&lt;b &amp; &quot;c&quot; &apos;d&apos;&gt;");
  Figure fig;
  fig.title = "<script>&";
  fig.xlabel = "x \"m\"";
  fig.line({0, 1}, {0, 1}, "R&D <fast>", "#f00\"");
  const std::string svg = fig.to_svg();
  CHECK(svg.find("<script>") == std::string::npos);
  CHECK(svg.find("&lt;script&gt;&amp;") != std::string::npos);
  CHECK(svg.find("R&amp;D &lt;fast&gt;") != std::string::npos);
  CHECK(svg.find("x &quot;m&quot;") != std::string::npos);
  CHECK(svg.find("#f00&quot;") != std::string::npos);
  CHECK(well_formed(svg));
}

TEST_CASE("mismatched lengths throw naming the series", "[plot]") {
  using Catch::Matchers::Contains;
  Figure fig;
  CHECK_THROWS_AS(fig.line({1, 2, 3}, {1, 2}, "lap 1"), std::invalid_argument);
  CHECK_THROWS_WITH(fig.line({1, 2, 3}, {1, 2}, "lap 1"), Contains("lap 1"));
  CHECK_THROWS_WITH(fig.scatter({1}, {}, "err"), Contains("err"));
  CHECK_THROWS_WITH(fig.colored_line({1, 2}, {1, 2}, {1}, "speed [km/h]"), Contains("speed [km/h]"));
  CHECK_THROWS_AS(fig.scatter({1}, {1}, "", "", -1.0), std::invalid_argument);
  CHECK_NOTHROW(fig.to_svg());  // rejected series leave nothing behind
  CHECK(fig.skipped_points() == 0);
  CHECK(polylines(fig.to_svg()).empty());
}

TEST_CASE("non-finite points are skipped, counted and reported", "[plot]") {
  const double nan = std::nan(""), inf = std::numeric_limits<double>::infinity();
  Figure fig;
  fig.line({0, 1, 2, 3, 4, 5}, {0, 1, nan, 3, 4, 5});
  fig.scatter({0, inf}, {0, 1});
  fig.colored_line({0, 1, 2}, {0, 1, 2}, {1, nan, 3}, "v");
  CHECK(fig.skipped_points() == 3);
  const std::string svg = fig.to_svg();
  CHECK(svg.find("3 non-finite points not drawn") != std::string::npos);
  CHECK(svg.find("nan") == std::string::npos);
  CHECK(svg.find("inf") == std::string::npos);
  const auto lines = polylines(svg);  // the NaN splits the line; the colored line has no 2-point piece
  REQUIRE(lines.size() == 2);
  CHECK(lines[0].size() == 2);
  CHECK(lines[1].size() == 3);
  CHECK(markers(svg).size() == 1);
  CHECK(well_formed(svg));

  Figure clean;
  clean.line({0, 1}, {0, 1});
  CHECK(clean.to_svg().find("non-finite") == std::string::npos);
  Figure all_bad;  // no drawable point at all still gives axes
  all_bad.line({nan, nan}, {inf, 1});
  CHECK(well_formed(all_bad.to_svg()));
  Figure huge;  // finite data whose span overflows a double
  huge.line({-1e308, 1e308}, {0, 1});
  const std::string hsvg = huge.to_svg();
  CHECK(well_formed(hsvg));
  CHECK(hsvg.find("nan") == std::string::npos);
  CHECK(hsvg.find("inf") == std::string::npos);
}

TEST_CASE("dense series are decimated but keep their endpoints", "[plot]") {
  const std::size_t n = 100000;
  std::vector<double> x(n), y(n), v(n);
  for (std::size_t i = 0; i < n; ++i) {
    x[i] = static_cast<double>(i) * 0.01;
    y[i] = std::sin(x[i] * 0.05) * 50;
    v[i] = 100 + 80 * std::sin(x[i] * 0.01);
  }
  Figure fig;
  fig.xlim = Limits{0, x.back()};
  fig.ylim = Limits{-50, 50};
  fig.line(x, y);
  const std::string svg = fig.to_svg();
  const Area a = plot_area(svg);
  const auto lines = polylines(svg);
  REQUIRE(lines.size() == 1);
  const auto& p = lines[0];
  double length = 0;
  for (std::size_t i = 1; i < p.size(); ++i)
    length += std::hypot(p[i].first - p[i - 1].first, p[i].second - p[i - 1].second);
  CHECK(p.size() < n / 5);
  CHECK(static_cast<double>(p.size()) <= length / 0.5 + 2);
  CHECK(p.front().first == Approx(a.x).margin(0.01));
  CHECK(p.front().second == Approx(a.y + a.h / 2).margin(0.01));
  CHECK(p.back().first == Approx(a.x + a.w).margin(0.01));
  CHECK(p.back().second == Approx(a.y + a.h / 2 - std::sin(x.back() * 0.05) * a.h / 2).margin(0.01));
  CHECK(svg.size() < 500'000);

  // A closed track lap coloured by speed: small file, ends at its start, colours span viridis.
  std::vector<double> tx(n), ty(n);
  for (std::size_t i = 0; i < n; ++i) {
    const double t = 2 * std::numbers::pi * static_cast<double>(i) / static_cast<double>(n - 1);
    tx[i] = 300 * std::cos(t);
    ty[i] = 150 * std::sin(t);
  }
  Figure track;
  track.equal_aspect = true;
  track.colored_line(tx, ty, v, "speed [km/h]");
  const std::string tsvg = track.to_svg();
  CHECK(tsvg.size() < 2'000'000);
  CHECK(tsvg.find("speed [km/h]") != std::string::npos);
  CHECK(tsvg.find("#440154") != std::string::npos);  // viridis(0) for the slowest segments
  CHECK(tsvg.find("#fde725") != std::string::npos);  // viridis(1) for the fastest
  const auto pieces = polylines(tsvg);
  REQUIRE(pieces.size() > 10);
  for (std::size_t i = 1; i < pieces.size(); ++i) CHECK(pieces[i].front() == pieces[i - 1].back());
  CHECK(pieces.front().front().first == Approx(pieces.back().back().first).margin(0.01));
  CHECK(pieces.front().front().second == Approx(pieces.back().back().second).margin(0.01));
  CHECK(well_formed(tsvg));

  // A g-g cloud: overlapping markers are merged.
  std::mt19937 rng(7);
  std::normal_distribution<double> g(0.0, 5.0);
  std::vector<double> ax(n), ay(n);
  for (std::size_t i = 0; i < n; ++i) ax[i] = g(rng), ay[i] = g(rng);
  Figure gg;
  gg.equal_aspect = true;
  gg.scatter(ax, ay, "samples");
  const std::string gsvg = gg.to_svg();
  const auto m = markers(gsvg);
  CHECK(m.size() < n);
  CHECK(m.size() > n / 10);
  CHECK(gsvg.find("stroke-width=\"3\" stroke-linecap=\"round\"") != std::string::npos);  // r = 1.5
  CHECK(gsvg.size() < 4'000'000);
}

TEST_CASE("a full figure is well-formed SVG", "[plot]") {
  Figure fig;
  fig.title = "g-g diagram";
  fig.xlabel = "a_x [m/s^2]";
  fig.ylabel = "a_y [m/s^2]";
  fig.equal_aspect = true;
  std::vector<double> cx, cy;
  for (int i = 0; i <= 72; ++i) {
    cx.push_back(12 * std::cos(i * std::numbers::pi / 36));
    cy.push_back(12 * std::sin(i * std::numbers::pi / 36));
  }
  fig.line(cx, cy, "friction circle", "#888");
  fig.scatter({1, -3, 8}, {2, 9, -4}, "samples");
  fig.colored_line({0, 1, 2}, {0, 1, 0}, {50, 100, 150}, "speed [km/h]");
  const std::string svg = fig.to_svg();
  CHECK(svg.rfind("<?xml", 0) == 0);
  CHECK(svg.find("xmlns=\"http://www.w3.org/2000/svg\"") != std::string::npos);
  CHECK(well_formed(svg));
  CHECK(svg.find("friction circle") != std::string::npos);
  CHECK(tags(svg.substr(svg.find("<g class=\"legend\">")), "circle").size() == 1);

  const auto dir = std::filesystem::temp_directory_path() / "ars_test_svg_plot";
  const auto file = dir / "sub" / "gg.svg";
  std::filesystem::remove_all(dir);
  fig.save_svg(file);  // creates the missing folders
  std::ifstream is(file, std::ios::binary);
  const std::string back((std::istreambuf_iterator<char>(is)), std::istreambuf_iterator<char>());
  CHECK(back == svg);
  if (std::system("command -v xmllint >/dev/null 2>&1") == 0) {
    const std::string cmd = "xmllint --noout '" + file.string() + "'";
    CHECK(std::system(cmd.c_str()) == 0);
  }

  // A regular file where a folder is needed makes the write fail.
  std::ofstream(dir / "blocker") << "x";
  CHECK_THROWS_AS(fig.save_svg(dir / "blocker" / "p.svg"), std::runtime_error);
  CHECK_THROWS_WITH(fig.save_svg(dir / "blocker" / "p.svg"), Catch::Matchers::Contains("p.svg"));
  std::filesystem::remove_all(dir);
}

TEST_CASE("numbers do not depend on the C locale", "[plot]") {
  const char* chosen = nullptr;
  for (const char* name : {"de_DE.UTF-8", "de_DE.utf8", "fr_FR.UTF-8"})
    if (std::setlocale(LC_NUMERIC, name)) {
      chosen = name;
      break;
    }
  if (!chosen) {
    WARN("no comma-decimal locale installed; locale check skipped");
    return;
  }
  Figure fig;
  fig.line({0, 0.5}, {0, 0.25});
  const std::string svg = fig.to_svg();
  std::setlocale(LC_NUMERIC, "C");
  CHECK(svg.find(">0.5</text>") != std::string::npos);
  CHECK(svg.find(">0,5<") == std::string::npos);
}
