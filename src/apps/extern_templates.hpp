#pragma once
// Explicit instantiation declarations of the templates the scenario runner (ars_apps) compiles
// once: a program that links ars_apps and includes this header calls ars_apps's copies instead
// of instantiating its own. The test build compiles the DDS nodes at -O0 (their glue is cheap to
// optimise away, not to compile) while the filter they run stays at the library's -O1.
// The definitions are at the end of estimation_runs.cpp.
#include "ars/estimation/eskf.hpp"
#include "ars/estimation/localizer.hpp"
#include "ars/sim/sim_estimator.hpp"

namespace ars::estimation {
extern template class Eskf<double>;
extern template class Localizer<sim::SimEstimator::kImus>;
}  // namespace ars::estimation
