#pragma once
/// The accepted range of every key and option, as Markdown: `ars-sim ranges` prints it and
/// docs/ranges.md is that output, checked by a test so the two cannot drift.
#include <string>

namespace ars::apps {

[[nodiscard]] std::string range_page();

}  // namespace ars::apps
