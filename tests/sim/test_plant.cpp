// Plant overrides: the simulated car's parameters against the nominal ones.
#include <catch2/catch.hpp>

#include "ars/model/tyre.hpp"
#include "ars/sim/scenario.hpp"

using namespace ars;

TEST_CASE("plant overrides scale the peak, the cornering stiffness B C D and the mass as named", "[sim][plant]") {
  const model::VehicleParams p = model::av24();
  sim::PlantOverrides o;
  CHECK(o.nominal());
  o.tyre_peak_scale = 0.9;
  o.cornering_stiffness_scale = 0.85;
  o.mass_scale = 1.05;
  CHECK_FALSE(o.nominal());
  const model::VehicleParams q = sim::plant_params(p, o);
  for (auto [a, b] : {std::pair{&p.tyre_lat_front, &q.tyre_lat_front}, {&p.tyre_lat_rear, &q.tyre_lat_rear}}) {
    CHECK(b->D0 == Approx(0.9 * a->D0));
    CHECK(b->B * b->C * b->D0 == Approx(0.85 * a->B * a->C * a->D0));
    // The slope of the force curve at zero slip per unit load, from the curve itself.
    const double h = 1e-6;
    const double k_nom = model::magic_formula(*a, h, a->Fz0) / h, k_plant = model::magic_formula(*b, h, b->Fz0) / h;
    CHECK(k_plant == Approx(0.85 * k_nom).epsilon(1e-6));
  }
  CHECK(q.tyre_lon_rear.D0 == Approx(0.9 * p.tyre_lon_rear.D0));
  CHECK(q.tyre_lon_rear.B == p.tyre_lon_rear.B);
  CHECK(q.mass == Approx(1.05 * p.mass));
  CHECK(q.Iz == Approx(1.05 * p.Iz));
  for (auto bad : {&sim::PlantOverrides::tyre_peak_scale, &sim::PlantOverrides::mass_scale,
                   &sim::PlantOverrides::cornering_stiffness_scale}) {
    sim::PlantOverrides b;
    b.*bad = 0.3;
    CHECK_THROWS_AS(sim::plant_params(p, b), InputError);
  }
  sim::PlantOverrides lat;
  lat.extra_latency = 0.3;
  CHECK_THROWS_AS(sim::plant_params(p, lat), InputError);
  sim::PlantOverrides off;
  off.steering_offset = 0.06;
  CHECK_THROWS_AS(sim::plant_params(p, off), InputError);
}
