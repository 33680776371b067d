#include "svg_plot.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <system_error>
#include <unordered_set>
#include <utility>

namespace ars::plot {
namespace {

constexpr std::array<const char*, 10> kPalette = {"#1f77b4", "#ff7f0e", "#2ca02c", "#d62728",
                                                  "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                                                  "#bcbd22", "#17becf"};

// Matplotlib's viridis sampled at t = 0, 0.1, ..., 1; linear interpolation between samples is
// visually indistinguishable at plot sizes and keeps perceptual uniformity.
constexpr double kViridis[11][3] = {
    {0.267004, 0.004874, 0.329415}, {0.282623, 0.140926, 0.457517}, {0.253935, 0.265254, 0.529983},
    {0.206756, 0.371758, 0.553117}, {0.163625, 0.471133, 0.558148}, {0.127568, 0.566949, 0.550556},
    {0.134692, 0.658636, 0.517649}, {0.266941, 0.748751, 0.440573}, {0.477504, 0.821444, 0.318195},
    {0.741388, 0.873449, 0.149561}, {0.993248, 0.906157, 0.143936}};

// Coloured lines are drawn as one polyline per run of equal colour; quantising to this many
// levels lets neighbouring segments merge, which keeps files small at no visible cost.
constexpr int kColorLevels = 64;

// Pixel coordinates beyond this are clamped: data far outside user-set limits would otherwise
// print hundreds of digits, and the clip path hides that region anyway.
constexpr double kMaxPixel = 1e6;

std::string viridis(double t) {
  t = std::clamp(std::isfinite(t) ? t : 0.0, 0.0, 1.0) * 10.0;
  const int i = std::min(static_cast<int>(t), 9);
  const double f = t - i;
  char buf[8];
  int rgb[3];
  for (int k = 0; k < 3; ++k) {
    const double v = kViridis[i][k] + f * (kViridis[i + 1][k] - kViridis[i][k]);
    rgb[k] = static_cast<int>(std::lround(v * 255.0));
  }
  std::snprintf(buf, sizeof buf, "#%02x%02x%02x", rgb[0], rgb[1], rgb[2]);  // integers only
  return buf;
}

// to_chars, unlike printf, ignores the C locale, so a German locale cannot turn "1.5" into "1,5".
std::string fixed(double v, int decimals) {
  char buf[64];
  auto r = std::abs(v) < 1e12
               ? std::to_chars(buf, buf + sizeof buf, v, std::chars_format::fixed, decimals)
               : std::to_chars(buf, buf + sizeof buf, v, std::chars_format::general, 6);
  return r.ec == std::errc{} ? std::string(buf, r.ptr) : std::string("0");
}

// Two decimals (1/100 px) with trailing zeros dropped: the bulk of a file is coordinates.
std::string coord(double px) {
  if (std::isnan(px)) px = 0.0;  // only from ranges whose span overflows; never print "nan"
  std::string s = fixed(std::clamp(px, -kMaxPixel, kMaxPixel), 2);
  if (s.find('.') != std::string::npos) {
    while (s.back() == '0') s.pop_back();
    if (s.back() == '.') s.pop_back();
  }
  return s == "-0" ? "0" : s;
}

std::string tick_label(double v, double step) {
  // Clamped as a double: casting an out-of-range double to int is undefined.
  const double d = -std::floor(std::log10(std::abs(step)) + 1e-9);
  const int decimals = std::isfinite(d) ? static_cast<int>(std::clamp(d, 0.0, 12.0)) : 0;
  return fixed(v, decimals);
}

struct Pt {
  double x, y, c;
};

// Maps data to pixels. SVG's y axis points down, hence the flip.
struct Frame {
  double left, top, w, h;
  Limits x, y;
  double px(double v) const { return left + (v - x.lo) / (x.hi - x.lo) * w; }
  double py(double v) const { return top + h - (v - y.lo) / (y.hi - y.lo) * h; }
};

// Widens an empty range so that a constant series still gets an axis.
Limits widen_degenerate(Limits r) {
  if (r.hi > r.lo) return r;
  const double half = r.lo == 0.0 ? 0.5 : std::abs(r.lo) * 0.05;
  return {r.lo - half, r.hi + half};
}

Limits checked(const Limits& l, const char* axis) {
  if (!(std::isfinite(l.lo) && std::isfinite(l.hi) && l.lo < l.hi))
    throw std::invalid_argument(std::string("ars::plot: ") + axis + "lim needs finite lo < hi");
  return l;
}

// Drops points closer than min_px to the previously kept one; sub-pixel detail is invisible
// but would dominate file size for long logs. The last point is always kept so lines end
// where the data ends.
std::vector<Pt> decimate(const std::vector<Pt>& run, double min_px) {
  std::vector<Pt> out;
  std::size_t last_kept = 0;
  for (std::size_t i = 0; i < run.size(); ++i) {
    if (out.empty() || std::hypot(run[i].x - out.back().x, run[i].y - out.back().y) >= min_px) {
      out.push_back(run[i]);
      last_kept = i;
    }
  }
  if (!run.empty() && last_kept + 1 != run.size()) out.push_back(run.back());
  return out;
}

void append_points(std::string& out, const std::vector<Pt>& pts, std::size_t from, std::size_t to) {
  for (std::size_t i = from; i < to; ++i) {
    if (i != from) out += ' ';
    out += coord(pts[i].x);
    out += ',';
    out += coord(pts[i].y);
  }
}

std::string text(double x, double y, std::string_view s, std::string_view attrs = "") {
  std::string out = "<text x=\"" + coord(x) + "\" y=\"" + coord(y) + "\"";
  if (!attrs.empty()) out += ' ';
  out += attrs;
  out += '>' + xml_escape(s) + "</text>\n";
  return out;
}

std::string hline(double x1, double x2, double y, std::string_view stroke) {
  return "<line x1=\"" + coord(x1) + "\" y1=\"" + coord(y) + "\" x2=\"" + coord(x2) + "\" y2=\"" +
         coord(y) + "\" stroke=\"" + std::string(stroke) + "\"/>\n";
}

std::string vline(double x, double y1, double y2, std::string_view stroke) {
  return "<line x1=\"" + coord(x) + "\" y1=\"" + coord(y1) + "\" x2=\"" + coord(x) + "\" y2=\"" +
         coord(y2) + "\" stroke=\"" + std::string(stroke) + "\"/>\n";
}

}  // namespace

std::vector<double> nice_ticks(double lo, double hi, int target_count) {
  if (!std::isfinite(lo) || !std::isfinite(hi)) return {};
  if (lo > hi) std::swap(lo, hi);
  if (lo == hi) return {lo};
  const double span = hi - lo;
  if (!std::isfinite(span)) return {};
  const double raw = span / std::max(1, target_count);
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  const double norm = raw / mag;
  const double step = (norm <= 1.0 ? 1.0 : norm <= 2.0 ? 2.0 : norm <= 5.0 ? 5.0 : 10.0) * mag;
  // Tolerances let a tick that equals an end up to rounding still count as inside.
  const double k0 = std::ceil(lo / step - 1e-9);
  const double k1 = std::floor(hi / step + 1e-9);
  std::vector<double> ticks;
  // The count is bounded by target_count + 1 in exact arithmetic; the cap guards huge magnitudes
  // where k0 + i can no longer be represented exactly.
  const double n = std::min(k1 - k0, 1000.0);
  for (int i = 0; i <= static_cast<int>(n); ++i) {
    const double v = (k0 + i) * step;
    ticks.push_back(std::abs(v) < step * 1e-9 ? 0.0 : v);  // no "-0" labels
  }
  return ticks;
}

std::string xml_escape(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  for (char ch : s) {
    switch (ch) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&apos;"; break;
      default: out += ch;
    }
  }
  return out;
}

void Figure::add(Series s) {
  const std::string name = (s.label.empty() ? std::string("#") + std::to_string(series_.size())
                                            : "'" + s.label + "'");
  if (s.x.size() != s.y.size())
    throw std::invalid_argument("ars::plot: series " + name + " has " + std::to_string(s.x.size()) +
                                " x values but " + std::to_string(s.y.size()) + " y values");
  if (s.kind == Kind::colored && s.c.size() != s.x.size())
    throw std::invalid_argument("ars::plot: series " + name + " has " + std::to_string(s.x.size()) +
                                " points but " + std::to_string(s.c.size()) + " colour values");
  if (!(std::isfinite(s.size) && s.size > 0.0))
    throw std::invalid_argument("ars::plot: series " + name + " needs a positive finite size");
  for (std::size_t i = 0; i < s.x.size(); ++i) {
    const bool c_ok = s.c.empty() || std::isfinite(s.c[i]);
    if (!(std::isfinite(s.x[i]) && std::isfinite(s.y[i]) && c_ok)) ++skipped_;
  }
  if (s.color.empty() && s.kind != Kind::colored) s.color = kPalette[palette_next_++ % kPalette.size()];
  series_.push_back(std::move(s));
}

void Figure::line(std::vector<double> x, std::vector<double> y, std::string label, std::string color,
                  double stroke_px) {
  add({Kind::line, std::move(x), std::move(y), {}, std::move(label), std::move(color), stroke_px});
}

void Figure::scatter(std::vector<double> x, std::vector<double> y, std::string label,
                     std::string color, double radius_px) {
  add({Kind::scatter, std::move(x), std::move(y), {}, std::move(label), std::move(color), radius_px});
}

void Figure::colored_line(std::vector<double> x, std::vector<double> y, std::vector<double> c,
                          std::string colorbar_label, double stroke_px) {
  add({Kind::colored, std::move(x), std::move(y), std::move(c), std::move(colorbar_label), "",
       stroke_px});
}

std::string Figure::to_svg() const {
  // Data ranges over drawable points only, so one NaN or inf cannot blow up the axes.
  const double inf = std::numeric_limits<double>::infinity();
  Limits dx{inf, -inf}, dy{inf, -inf}, dc{inf, -inf};
  const Series* bar = nullptr;
  auto valid = [](const Series& s, std::size_t i) {
    return std::isfinite(s.x[i]) && std::isfinite(s.y[i]) && (s.c.empty() || std::isfinite(s.c[i]));
  };
  for (const Series& s : series_) {
    if (s.kind == Kind::colored && !bar) bar = &s;
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      if (!valid(s, i)) continue;
      dx = {std::min(dx.lo, s.x[i]), std::max(dx.hi, s.x[i])};
      dy = {std::min(dy.lo, s.y[i]), std::max(dy.hi, s.y[i])};
      if (s.kind == Kind::colored) dc = {std::min(dc.lo, s.c[i]), std::max(dc.hi, s.c[i])};
    }
  }
  auto auto_range = [](Limits d) {
    if (!(d.lo <= d.hi)) return Limits{0.0, 1.0};  // nothing drawable
    d = widen_degenerate(d);
    const double m = 0.03 * (d.hi - d.lo);  // keeps markers at the extremes off the frame
    return Limits{d.lo - m, d.hi + m};
  };
  const Limits crange = dc.lo <= dc.hi ? widen_degenerate(dc) : Limits{0.0, 1.0};

  const double W = width_px, H = height_px;
  const double right_margin = bar ? 110.0 : 20.0;
  Frame f{72.0, 40.0, std::max(10.0, W - 72.0 - right_margin), std::max(10.0, H - 40.0 - 62.0),
          xlim ? checked(*xlim, "x") : auto_range(dx), ylim ? checked(*ylim, "y") : auto_range(dy)};
  if (equal_aspect) {
    // Widen whichever axis has more pixels per unit so both end up with the coarser scale.
    const double scale = std::min(f.w / (f.x.hi - f.x.lo), f.h / (f.y.hi - f.y.lo));
    const double cx = 0.5 * (f.x.lo + f.x.hi), cy = 0.5 * (f.y.lo + f.y.hi);
    f.x = {cx - 0.5 * f.w / scale, cx + 0.5 * f.w / scale};
    f.y = {cy - 0.5 * f.h / scale, cy + 0.5 * f.h / scale};
  }

  std::string out;
  out += "<?xml version=\"1.0\" encoding=\"UTF-8\" standalone=\"no\"?>\n";
  out += "<svg xmlns=\"http://www.w3.org/2000/svg\" version=\"1.1\" width=\"" + std::to_string(width_px) +
         "\" height=\"" + std::to_string(height_px) + "\" viewBox=\"0 0 " + std::to_string(width_px) +
         " " + std::to_string(height_px) + "\" font-family=\"sans-serif\" font-size=\"12\">\n";
  const std::string area = "x=\"" + coord(f.left) + "\" y=\"" + coord(f.top) + "\" width=\"" +
                           coord(f.w) + "\" height=\"" + coord(f.h) + "\"";
  out += "<defs><clipPath id=\"plot-clip\"><rect " + area + "/></clipPath>";
  if (bar) {
    out += "<linearGradient id=\"cbar-grad\" x1=\"0\" y1=\"1\" x2=\"0\" y2=\"0\">";
    for (int i = 0; i <= 10; ++i)
      out += "<stop offset=\"" + fixed(i / 10.0, 1) + "\" stop-color=\"" + viridis(i / 10.0) + "\"/>";
    out += "</linearGradient>";
  }
  out += "</defs>\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";

  // Grid and tick labels; about one tick per 80 px horizontally and 50 px vertically.
  const std::vector<double> xt = nice_ticks(f.x.lo, f.x.hi, std::max(2, static_cast<int>(f.w / 80)));
  const std::vector<double> yt = nice_ticks(f.y.lo, f.y.hi, std::max(2, static_cast<int>(f.h / 50)));
  const double xstep = xt.size() > 1 ? xt[1] - xt[0] : 1.0;
  const double ystep = yt.size() > 1 ? yt[1] - yt[0] : 1.0;
  out += "<g class=\"grid\" stroke-width=\"1\">\n";
  for (double v : xt) out += vline(f.px(v), f.top, f.top + f.h, "#e5e5e5");
  for (double v : yt) out += hline(f.left, f.left + f.w, f.py(v), "#e5e5e5");
  out += "</g>\n<g class=\"ticks\" fill=\"#333\">\n";
  for (double v : xt) {
    out += vline(f.px(v), f.top + f.h, f.top + f.h + 5, "#333");
    out += text(f.px(v), f.top + f.h + 18, tick_label(v, xstep), "text-anchor=\"middle\"");
  }
  for (double v : yt) {
    out += hline(f.left - 5, f.left, f.py(v), "#333");
    out += text(f.left - 8, f.py(v) + 4, tick_label(v, ystep), "text-anchor=\"end\"");
  }
  out += "</g>\n";

  // Series, clipped to the plot area, in the order they were added.
  out += "<g clip-path=\"url(#plot-clip)\">\n";
  for (const Series& s : series_) {
    std::vector<std::vector<Pt>> runs(1);  // pieces of consecutive drawable points
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      if (valid(s, i))
        runs.back().push_back({f.px(s.x[i]), f.py(s.y[i]), s.c.empty() ? 0.0 : s.c[i]});
      else if (!runs.back().empty())
        runs.emplace_back();
    }
    if (s.kind == Kind::scatter) {
      // Markers are zero-length subpaths with round caps (a circle per SVG 1.1, 11.4): ~15 bytes
      // each instead of ~40 for <circle>, which matters for 100k-sample clouds.
      const std::string head = "<path class=\"scatter\" fill=\"none\" stroke=\"" +
                               xml_escape(s.color) + "\" stroke-width=\"" + coord(2 * s.size) +
                               "\" stroke-linecap=\"round\" d=\"";
      // One marker per cell of a quarter diameter: overlapping markers add bytes, not ink.
      const double cell = std::max(0.5, 0.5 * s.size);
      std::unordered_set<std::uint64_t> seen;
      std::size_t in_path = 0;
      for (const auto& run : runs) {
        for (const Pt& p : run) {
          if (p.x < f.left - s.size || p.x > f.left + f.w + s.size || p.y < f.top - s.size ||
              p.y > f.top + f.h + s.size)
            continue;  // fully clipped
          const auto ix = static_cast<std::uint64_t>(std::lround(p.x / cell) + (1 << 20));
          const auto iy = static_cast<std::uint64_t>(std::lround(p.y / cell) + (1 << 20));
          if (!seen.insert(ix << 32 | iy).second) continue;
          if (in_path == 0) out += head;
          out += 'M' + coord(p.x) + ' ' + coord(p.y) + "h0";
          if (++in_path == 4096) {  // bounded attribute length for strict XML parsers
            out += "\"/>\n";
            in_path = 0;
          }
        }
      }
      if (in_path > 0) out += "\"/>\n";
      continue;
    }
    const bool colored = s.kind == Kind::colored;
    out += "<g class=\"" + std::string(colored ? "colored-line" : "line") +
           "\" fill=\"none\" stroke-width=\"" + coord(s.size) +
           "\" stroke-linejoin=\"round\" stroke-linecap=\"round\"";
    if (!colored) out += " stroke=\"" + xml_escape(s.color) + "\"";
    out += ">\n";
    for (const auto& raw : runs) {
      const std::vector<Pt> pts = decimate(raw, 0.5);
      if (pts.size() < 2) continue;
      if (!colored) {
        out += "<polyline points=\"";
        append_points(out, pts, 0, pts.size());
        out += "\"/>\n";
        continue;
      }
      auto level = [&](std::size_t i) {  // colour of the segment ending at point i
        const double t = (0.5 * (pts[i - 1].c + pts[i].c) - crange.lo) / (crange.hi - crange.lo);
        return std::clamp(static_cast<int>(std::lround(t * (kColorLevels - 1))), 0, kColorLevels - 1);
      };
      for (std::size_t i = 1; i < pts.size();) {
        const int lv = level(i);
        std::size_t j = i + 1;
        while (j < pts.size() && level(j) == lv) ++j;
        out += "<polyline stroke=\"" + viridis(static_cast<double>(lv) / (kColorLevels - 1)) +
               "\" points=\"";
        append_points(out, pts, i - 1, j);
        out += "\"/>\n";
        i = j;
      }
    }
    out += "</g>\n";
  }
  out += "</g>\n<rect class=\"plot-area\" " + area + " fill=\"none\" stroke=\"#333\"/>\n";

  // Legend, top right inside the plot, for labelled line and scatter series.
  std::vector<const Series*> entries;
  std::size_t longest = 0;
  for (const Series& s : series_) {
    if (s.kind == Kind::colored || s.label.empty()) continue;
    entries.push_back(&s);
    longest = std::max(longest, s.label.size());
  }
  if (!entries.empty()) {
    const double bw = 44.0 + 7.0 * static_cast<double>(longest);  // ~7 px per 12 px glyph
    const double bx = f.left + f.w - bw - 10, by = f.top + 10;
    out += "<g class=\"legend\">\n<rect x=\"" + coord(bx) + "\" y=\"" + coord(by) + "\" width=\"" +
           coord(bw) + "\" height=\"" + coord(8.0 + 18.0 * static_cast<double>(entries.size())) +
           "\" fill=\"white\" fill-opacity=\"0.85\" stroke=\"#999\"/>\n";
    for (std::size_t i = 0; i < entries.size(); ++i) {
      const Series& s = *entries[i];
      const double y = by + 16.0 + 18.0 * static_cast<double>(i);
      const std::string col = xml_escape(s.color);
      if (s.kind == Kind::line)
        out += "<line x1=\"" + coord(bx + 8) + "\" y1=\"" + coord(y - 4) + "\" x2=\"" + coord(bx + 30) +
               "\" y2=\"" + coord(y - 4) + "\" stroke=\"" + col + "\" stroke-width=\"2\"/>\n";
      else
        out += "<circle cx=\"" + coord(bx + 19) + "\" cy=\"" + coord(y - 4) + "\" r=\"3.5\" fill=\"" +
               col + "\"/>\n";
      out += text(bx + 36, y, s.label);
    }
    out += "</g>\n";
  }

  if (bar) {
    const double bx = f.left + f.w + 20, bwid = 16;
    out += "<g class=\"colorbar\">\n<rect x=\"" + coord(bx) + "\" y=\"" + coord(f.top) + "\" width=\"" +
           coord(bwid) + "\" height=\"" + coord(f.h) + "\" fill=\"url(#cbar-grad)\" stroke=\"#333\"/>\n";
    const std::vector<double> ct =
        nice_ticks(crange.lo, crange.hi, std::max(2, static_cast<int>(f.h / 50)));
    const double cstep = ct.size() > 1 ? ct[1] - ct[0] : 1.0;
    for (double v : ct) {
      const double y = f.top + f.h - (v - crange.lo) / (crange.hi - crange.lo) * f.h;
      out += hline(bx + bwid, bx + bwid + 4, y, "#333");
      out += text(bx + bwid + 7, y + 4, tick_label(v, cstep));
    }
    const double lx = bx + bwid + 62, ly = f.top + 0.5 * f.h;
    out += "<text transform=\"translate(" + coord(lx) + "," + coord(ly) +
           ") rotate(90)\" text-anchor=\"middle\">" + xml_escape(bar->label) + "</text>\n</g>\n";
  }

  if (!title.empty()) out += text(0.5 * W, 24, title, "text-anchor=\"middle\" font-size=\"16\"");
  if (!xlabel.empty()) out += text(f.left + 0.5 * f.w, f.top + f.h + 40, xlabel, "text-anchor=\"middle\"");
  if (!ylabel.empty())
    out += "<text transform=\"translate(18," + coord(f.top + 0.5 * f.h) +
           ") rotate(-90)\" text-anchor=\"middle\">" + xml_escape(ylabel) + "</text>\n";
  if (skipped_ > 0)
    out += text(8, H - 6, std::to_string(skipped_) +
                    (skipped_ == 1 ? " non-finite point not drawn" : " non-finite points not drawn"),
                "class=\"footnote\" font-size=\"11\" fill=\"#a00\"");
  out += "</svg>\n";
  return out;
}

void Figure::save_svg(const std::filesystem::path& file) const {
  const std::string svg = to_svg();
  if (file.has_parent_path()) {
    std::error_code ec;  // a failure here surfaces as the open failure below
    std::filesystem::create_directories(file.parent_path(), ec);
  }
  std::ofstream os(file, std::ios::binary);
  if (os) os.write(svg.data(), static_cast<std::streamsize>(svg.size()));
  os.close();
  if (!os) throw std::runtime_error("ars::plot: cannot write SVG file '" + file.string() + "'");
}

}  // namespace ars::plot
