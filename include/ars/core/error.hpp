#pragma once
/// @file error.hpp
/// Errors raised at the library's boundaries (file readers, parameter checks). Real-time paths
/// return typed statuses instead; these exceptions are for setup-time input.
#include <stdexcept>
#include <string>

namespace ars {

/// Bad input at a boundary: the message names what was wrong and where.
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Bad input in a text file: the message carries the file name and the 1-based line.
class ParseError : public InputError {
 public:
  ParseError(const std::string& source, int line, const std::string& what)
      : InputError(source + ":" + std::to_string(line) + ": " + what), line_(line) {}
  [[nodiscard]] int line() const noexcept { return line_; }

 private:
  int line_;
};

}  // namespace ars
