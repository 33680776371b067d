#pragma once
/// Minimal dependency-free SVG plotting: enough for the demo's track, speed, error and g-g plots,
/// so that a machine with only a compiler can still produce figures that open in a browser.
#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace ars::plot {

/// A fixed axis range, lo < hi.
struct Limits {
  double lo = 0.0, hi = 1.0;
};

/// Round tick values k*step inside [lo, hi], step = {1,2,5}*10^n chosen so that there are at most
/// about target_count intervals. Empty for non-finite input; {lo} when lo == hi.
std::vector<double> nice_ticks(double lo, double hi, int target_count);

/// Escapes & < > " ' so text is safe both as element content and inside attribute values.
std::string xml_escape(std::string_view text);

/// One plot: add series, then write. Each series keeps its own copy of the data.
struct Figure {
  std::string title, xlabel, ylabel;
  bool equal_aspect = false;  ///< same pixels per unit on both axes (the shorter range is widened)
  int width_px = 900, height_px = 650;
  std::optional<Limits> xlim, ylim;  ///< unset: data range plus a small margin

  /// Polyline; non-finite points break it into pieces. color "" = next palette colour.
  void line(std::vector<double> x, std::vector<double> y, std::string label = "",
            std::string color = "", double stroke_px = 1.5);
  /// Filled circles of radius_px.
  void scatter(std::vector<double> x, std::vector<double> y, std::string label = "",
               std::string color = "", double radius_px = 1.5);
  /// Segments coloured by c (viridis-like), with a colour bar. All coloured lines of a figure
  /// share one colour scale; the bar takes the label of the first.
  void colored_line(std::vector<double> x, std::vector<double> y, std::vector<double> c,
                    std::string colorbar_label, double stroke_px = 2.0);

  /// Throws std::runtime_error naming the file when it cannot be written. Creates missing
  /// parent folders.
  void save_svg(const std::filesystem::path& file) const;
  std::string to_svg() const;

  /// Points with a non-finite coordinate (x, y or c) over all series; they are not drawn and
  /// the SVG says how many.
  std::size_t skipped_points() const { return skipped_; }

 private:
  enum class Kind { line, scatter, colored };
  struct Series {
    Kind kind;
    std::vector<double> x, y, c;
    std::string label, color;
    double size;  ///< stroke width or marker radius in px
  };
  void add(Series s);

  std::vector<Series> series_;
  std::size_t skipped_ = 0;
  std::size_t palette_next_ = 0;
};

}  // namespace ars::plot
