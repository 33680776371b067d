#pragma once
/// @file oriented_box.hpp
/// Overlap of two oriented rectangles by the separating-axis theorem: two convex polygons are
/// disjoint iff their projections on some edge normal are (Gottschalk, Lin and Manocha 1996,
/// "OBBTree", sec. 4, in 2-D). A rectangle has two edge normals, so four axes decide it. The
/// simulator scores contacts with it, the Frenet planner checks its candidates with it.
#include <array>
#include <cmath>

#include <Eigen/Core>

namespace ars {

struct OrientedBox {
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();  ///< [m], map frame
  double heading = 0.0;                              ///< [rad] of the long axis
  double half_length = 0.0, half_width = 0.0;        ///< [m], >= 0
};

/// True when the two rectangles overlap or touch.
[[nodiscard]] inline bool boxes_overlap(const OrientedBox& a, const OrientedBox& b) {
  const std::array<Eigen::Vector2d, 4> axes{Eigen::Vector2d(std::cos(a.heading), std::sin(a.heading)),
                                            Eigen::Vector2d(-std::sin(a.heading), std::cos(a.heading)),
                                            Eigen::Vector2d(std::cos(b.heading), std::sin(b.heading)),
                                            Eigen::Vector2d(-std::sin(b.heading), std::cos(b.heading))};
  const Eigen::Vector2d d = b.centre - a.centre;
  for (const auto& ax : axes) {
    const double ra = a.half_length * std::abs(ax.dot(axes[0])) + a.half_width * std::abs(ax.dot(axes[1]));
    const double rb = b.half_length * std::abs(ax.dot(axes[2])) + b.half_width * std::abs(ax.dot(axes[3]));
    if (std::abs(d.dot(ax)) > ra + rb) return false;
  }
  return true;
}

/// Radius of the circle around the box's centre that holds it: the cheap first test.
[[nodiscard]] inline double bounding_radius(const OrientedBox& b) { return std::hypot(b.half_length, b.half_width); }

}  // namespace ars
