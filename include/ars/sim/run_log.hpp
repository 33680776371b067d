#pragma once
/// @file run_log.hpp
/// Column-oriented run log: fixed columns chosen at setup, rows appended at the log rate into
/// storage reserved up front, written as CSV.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace ars::sim {

class RunLog {
 public:
  RunLog() = default;
  explicit RunLog(std::vector<std::string> columns, std::size_t reserve_rows = 0) : columns_(std::move(columns)) {
    data_.reserve(reserve_rows * columns_.size());
  }

  [[nodiscard]] const std::vector<std::string>& columns() const { return columns_; }
  [[nodiscard]] std::size_t rows() const { return columns_.empty() ? 0 : data_.size() / columns_.size(); }
  [[nodiscard]] double at(std::size_t row, std::size_t col) const { return data_[row * columns_.size() + col]; }

  /// Column index by name; throws std::out_of_range naming the column.
  [[nodiscard]] std::size_t index(const std::string& name) const {
    for (std::size_t i = 0; i < columns_.size(); ++i)
      if (columns_[i] == name) return i;
    throw std::out_of_range("run log has no column '" + name + "'");
  }
  [[nodiscard]] std::vector<double> column(const std::string& name) const {
    const std::size_t c = index(name);
    std::vector<double> out(rows());
    for (std::size_t r = 0; r < out.size(); ++r) out[r] = at(r, c);
    return out;
  }

  /// Appends one row; `values` must have one entry per column.
  template <typename Range>
  void append(const Range& values) {
    if (values.size() != columns_.size()) throw std::invalid_argument("run log row has the wrong width");
    data_.insert(data_.end(), values.begin(), values.end());
  }

  void write_csv(const std::filesystem::path& file) const {
    std::ofstream out(file);
    if (!out) throw std::runtime_error("cannot write run log to " + file.string());
    for (std::size_t i = 0; i < columns_.size(); ++i) out << (i ? "," : "") << columns_[i];
    out << '\n';
    char buf[32];
    for (std::size_t r = 0; r < rows(); ++r) {
      for (std::size_t c = 0; c < columns_.size(); ++c) {
        std::snprintf(buf, sizeof buf, "%.9g", at(r, c));
        out << (c ? "," : "") << buf;
      }
      out << '\n';
    }
    if (!out) throw std::runtime_error("error while writing " + file.string());
  }

 private:
  std::vector<std::string> columns_;
  std::vector<double> data_;
};

}  // namespace ars::sim
