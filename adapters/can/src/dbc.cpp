#include "ars/can/dbc.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <system_error>

#include "ars/can/codec.hpp"
#include "ars/core/bounded_io.hpp"

namespace ars::can {

const Signal* Message::find_signal(std::string_view n) const {
  for (const auto& s : signals)
    if (s.name == n) return &s;
  return nullptr;
}

const Message* Database::find(std::uint32_t id, bool extended) const {
  for (const auto& m : messages)
    if (!m.pseudo && m.id == id && m.extended == extended) return &m;
  return nullptr;
}

const Message* Database::find(std::string_view name) const {
  for (const auto& m : messages)
    if (m.name == name) return &m;
  return nullptr;
}

const Message& Database::at(std::string_view name) const {
  if (const Message* m = find(name)) return *m;
  throw std::out_of_range(file + ": no message '" + std::string(name) + "' in the database");
}

namespace {

enum class Tok : std::uint8_t { Ident, Number, String, Punct, End };

struct Token {
  Tok kind = Tok::End;
  std::string_view text;  ///< for strings, the contents without quotes
  std::size_t line = 0;
  std::size_t column = 0;  ///< 0-based; statements at column 0, NS_ entries indented
};

bool ident_start(char c) { return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || c == '_'; }
bool ident_char(char c) { return ident_start(c) || (c >= '0' && c <= '9'); }
bool digit(char c) { return c >= '0' && c <= '9'; }

class Lexer {
 public:
  Lexer(std::string_view text, const std::string& file, const DbcReadSettings& s) : t_(text), file_(file), s_(s) {}

  Token next() {
    skip_space();
    Token tok;
    tok.line = line_;
    tok.column = pos_ - line_start_;
    if (pos_ >= t_.size()) return tok;
    const char c = t_[pos_];
    const std::size_t b = pos_;
    if (c == '"') {
      ++pos_;
      while (pos_ < t_.size() && t_[pos_] != '"') {
        if (t_[pos_] == '\\' && pos_ + 1 < t_.size()) ++pos_;
        if (t_[pos_] == '\n') new_line(pos_ + 1);
        ++pos_;
        if (pos_ - b > s_.max_string) throw DbcError(file_, tok.line, "a quoted string is longer than " + std::to_string(s_.max_string) + " characters");
      }
      if (pos_ >= t_.size()) throw DbcError(file_, tok.line, "unterminated string");
      ++pos_;
      tok.kind = Tok::String;
      tok.text = t_.substr(b + 1, pos_ - b - 2);
      return tok;
    }
    if (ident_start(c)) {
      while (pos_ < t_.size() && ident_char(t_[pos_])) ++pos_;
      tok.kind = Tok::Ident;
    } else if (digit(c) || ((c == '-' || c == '+') && pos_ + 1 < t_.size() && (digit(t_[pos_ + 1]) || t_[pos_ + 1] == '.')) ||
               (c == '.' && pos_ + 1 < t_.size() && digit(t_[pos_ + 1]))) {
      ++pos_;
      while (pos_ < t_.size()) {
        const char d = t_[pos_];
        if (digit(d) || d == '.' || d == 'e' || d == 'E' || d == 'x' || d == 'X' || (d >= 'a' && d <= 'f') || (d >= 'A' && d <= 'F')) {
          ++pos_;
        } else if ((d == '-' || d == '+') && (t_[pos_ - 1] == 'e' || t_[pos_ - 1] == 'E')) {
          ++pos_;
        } else {
          break;
        }
      }
      tok.kind = Tok::Number;
    } else {
      ++pos_;
      tok.kind = Tok::Punct;
    }
    tok.text = t_.substr(b, pos_ - b);
    return tok;
  }

 private:
  void new_line(std::size_t start) {
    ++line_;
    line_start_ = start;
  }
  void skip_space() {
    while (pos_ < t_.size()) {
      const char c = t_[pos_];
      if (c == '\n') {
        ++pos_;
        new_line(pos_);
      } else if (c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v') {
        ++pos_;
      } else if (c == '/' && pos_ + 1 < t_.size() && t_[pos_ + 1] == '/') {  // comment to the line end
        while (pos_ < t_.size() && t_[pos_] != '\n') ++pos_;
      } else {
        break;
      }
    }
  }

  std::string_view t_;
  const std::string& file_;
  const DbcReadSettings& s_;
  std::size_t pos_ = 0, line_ = 1, line_start_ = 0;
};

class Parser {
 public:
  Parser(std::string_view text, const std::string& file, const DbcReadSettings& s) : lex_(text, file, s), file_(file), s_(s) {
    advance();
  }

  Database run() {
    db_.file = file_;
    while (cur_.kind != Tok::End) {
      if (cur_.kind != Tok::Ident) throw error("expected a keyword, found '" + std::string(cur_.text) + "'");
      const std::string_view kw = cur_.text;
      if (kw == "VERSION") {
        advance();
        db_.version = std::string(expect(Tok::String, "the version string").text);
      } else if (kw == "NS_") {
        skip_block_indented();
      } else if (kw == "BS_" || kw == "BU_") {
        skip_same_line();
      } else if (kw == "BO_") {
        parse_message();
      } else if (kw == "SG_") {
        throw error("SG_ outside a message (a signal must follow its BO_ line)");
      } else if (kw == "CM_") {
        parse_comment();
      } else if (kw == "BA_DEF_" || kw == "BA_DEF_DEF_" || kw == "BA_DEF_REL_" || kw == "BA_DEF_DEF_REL_" || kw == "BA_REL_") {
        skip_statement();  // attribute definitions: only the values (BA_) are used
      } else if (kw == "BA_") {
        parse_attribute();
      } else if (kw == "VAL_") {
        parse_value_table();
      } else if (kw == "SIG_VALTYPE_") {
        parse_valtype();
      } else if (kw == "SG_MUL_VAL_") {
        throw error("extended multiplexing (SG_MUL_VAL_) is not supported");
      } else {
        skip_statement();
      }
    }
    validate();
    return std::move(db_);
  }

 private:
  DbcError error(const std::string& what) const { return DbcError(file_, cur_.line, what); }
  void advance() { cur_ = lex_.next(); }
  Token expect(Tok k, const char* what) {
    if (cur_.kind != k) throw error(std::string("expected ") + what + ", found '" + (cur_.kind == Tok::End ? std::string("end of file") : std::string(cur_.text)) + "'");
    Token t = cur_;
    advance();
    return t;
  }
  void expect_punct(char c) {
    if (cur_.kind != Tok::Punct || cur_.text.size() != 1 || cur_.text[0] != c)
      throw error(std::string("expected '") + c + "', found '" + (cur_.kind == Tok::End ? std::string("end of file") : std::string(cur_.text)) + "'");
    advance();
  }
  bool at_punct(char c) const { return cur_.kind == Tok::Punct && cur_.text.size() == 1 && cur_.text[0] == c; }

  double number(const char* what) {
    const Token t = expect(Tok::Number, what);
    double v = 0.0;
    std::string_view s = t.text;
    if (!s.empty() && s.front() == '+') s.remove_prefix(1);
    const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
    if (r.ec != std::errc() || r.ptr != s.data() + s.size() || !std::isfinite(v))
      throw DbcError(file_, t.line, std::string("bad number '") + std::string(t.text) + "' for " + what);
    return v;
  }
  std::uint64_t unsigned_integer(const char* what, std::uint64_t max) {
    const Token t = expect(Tok::Number, what);
    std::uint64_t v = 0;
    const auto r = std::from_chars(t.text.data(), t.text.data() + t.text.size(), v);
    if (r.ec != std::errc() || r.ptr != t.text.data() + t.text.size() || v > max)
      throw DbcError(file_, t.line, std::string("bad ") + what + " '" + std::string(t.text) + "' (an integer in 0.." + std::to_string(max) + ")");
    return v;
  }
  std::int64_t signed_integer(const char* what) {
    const Token t = expect(Tok::Number, what);
    std::int64_t v = 0;
    std::string_view s = t.text;
    if (!s.empty() && s.front() == '+') s.remove_prefix(1);
    const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
    if (r.ec != std::errc() || r.ptr != s.data() + s.size()) {
      // Some tools write table values as 1.0; accept integral reals.
      double d = 0.0;
      const auto r2 = std::from_chars(s.data(), s.data() + s.size(), d);
      if (r2.ec != std::errc() || r2.ptr != s.data() + s.size() || d != std::floor(d) || std::abs(d) > 9.0e18)
        throw DbcError(file_, t.line, std::string("bad ") + what + " '" + std::string(t.text) + "' (an integer)");
      v = static_cast<std::int64_t>(d);
    }
    return v;
  }

  void skip_statement() {
    const std::string kw(cur_.text);
    const std::size_t line = cur_.line;
    ++db_.skipped[kw];
    advance();
    while (cur_.kind != Tok::End && !at_punct(';')) advance();
    if (cur_.kind == Tok::End) throw DbcError(file_, line, kw + " statement has no closing ';'");
    advance();
  }
  void skip_block_indented() {  // NS_ : then indented names
    ++db_.skipped[std::string(cur_.text)];
    const std::size_t line = cur_.line;
    advance();
    if (at_punct(':')) advance();
    while (cur_.kind != Tok::End && (cur_.line == line || cur_.column > 0)) advance();
  }
  void skip_same_line() {  // BS_: [baud...], BU_: nodes
    ++db_.skipped[std::string(cur_.text)];
    const std::size_t line = cur_.line;
    advance();
    while (cur_.kind != Tok::End && cur_.line == line) advance();
  }

  Message* message_by_id(std::uint64_t raw_id, std::size_t line) {
    for (std::size_t i = 0; i < entries_.size(); ++i)
      if (entries_[i] == raw_id) return &db_.messages[i];
    throw DbcError(file_, line, "no message with id " + std::to_string(raw_id) + " (defined by BO_)");
  }
  Signal* signal_by_name(Message& m, std::string_view name, std::size_t line) {
    for (auto& s : m.signals)
      if (s.name == name) return &s;
    throw DbcError(file_, line, "message '" + m.name + "' has no signal '" + std::string(name) + "'");
  }

  void parse_message() {
    const std::size_t line = cur_.line;
    advance();
    if (db_.messages.size() >= s_.max_messages)
      throw error("more than " + std::to_string(s_.max_messages) + " messages; the limit is max_messages");
    const std::uint64_t raw_id = unsigned_integer("message id", 0xFFFFFFFFull);
    Message m;
    m.line = line;
    m.extended = (raw_id & 0x80000000ull) != 0;
    const std::uint64_t id = raw_id & 0x7FFFFFFFull;
    if (id > (m.extended ? 0x1FFFFFFFull : 0x7FFull)) {
      // Vector's tools park signals that belong to no message under 0xC0000000.
      if (raw_id == 0xC0000000ull) m.pseudo = true;
      else throw DbcError(file_, line, "message id " + std::to_string(raw_id) + " is outside the " + (m.extended ? "29" : "11") + "-bit range");
    }
    m.id = static_cast<std::uint32_t>(id);
    m.name = std::string(expect(Tok::Ident, "the message name").text);
    expect_punct(':');
    const std::uint64_t dlc = unsigned_integer("DLC", 64);
    if (dlc > 8) throw DbcError(file_, line, "message '" + m.name + "' has DLC " + std::to_string(dlc) + "; CAN FD messages (DLC > 8) are not supported");
    m.dlc = static_cast<std::uint8_t>(dlc);
    m.transmitter = std::string(expect(Tok::Ident, "the transmitter").text);
    while (cur_.kind == Tok::Ident && cur_.text == "SG_") parse_signal(m);
    db_.messages.push_back(std::move(m));
    entries_.push_back(raw_id);
  }

  void parse_signal(Message& m) {
    const std::size_t line = cur_.line;
    advance();
    if (m.signals.size() >= s_.max_signals_per_message)
      throw error("message '" + m.name + "' has more than " + std::to_string(s_.max_signals_per_message) + " signals");
    Signal s;
    s.line = line;
    s.name = std::string(expect(Tok::Ident, "the signal name").text);
    if (cur_.kind == Tok::Ident) {  // multiplexing mark: M, mN or mNM
      const std::string_view mk = cur_.text;
      if (mk == "M") {
        s.is_multiplexer = true;
      } else if (mk.size() >= 2 && mk[0] == 'm') {
        std::string_view digits = mk.substr(1);
        if (!digits.empty() && digits.back() == 'M') throw error("extended multiplexing ('" + std::string(mk) + "') is not supported");
        std::uint32_t v = 0;
        const auto r = std::from_chars(digits.data(), digits.data() + digits.size(), v);
        if (r.ec != std::errc() || r.ptr != digits.data() + digits.size()) throw error("bad multiplexing mark '" + std::string(mk) + "'");
        s.mux_value = v;
      } else {
        throw error("expected ':' or a multiplexing mark after signal '" + s.name + "', found '" + std::string(mk) + "'");
      }
      advance();
    }
    expect_punct(':');
    s.start_bit = static_cast<std::uint16_t>(unsigned_integer("start bit", 511));
    expect_punct('|');
    s.length = static_cast<std::uint16_t>(unsigned_integer("signal length", 64));
    if (s.length == 0) throw error("signal '" + s.name + "' has length 0");
    expect_punct('@');
    const Token order = expect(Tok::Number, "the byte order (0 or 1)");
    // The lexer reads "1-" as one number only when a digit follows, so the sign is its own token
    // here, except in "@1+(...": handle a sign glued to the order digit too.
    std::string_view ot = order.text;
    char sign = 0;
    if (ot.size() == 2 && (ot[1] == '+' || ot[1] == '-')) {
      sign = ot[1];
      ot = ot.substr(0, 1);
    }
    if (ot != "0" && ot != "1") throw DbcError(file_, order.line, "byte order must be 0 (Motorola) or 1 (Intel), found '" + std::string(order.text) + "'");
    s.order = ot == "1" ? ByteOrder::Intel : ByteOrder::Motorola;
    if (!sign) {
      if (at_punct('+') || at_punct('-')) {
        sign = cur_.text[0];
        advance();
      } else {
        throw error("expected '+' or '-' (the sign) after the byte order of signal '" + s.name + "'");
      }
    }
    s.is_signed = sign == '-';
    expect_punct('(');
    s.factor = number("the factor");
    expect_punct(',');
    s.offset = number("the offset");
    expect_punct(')');
    expect_punct('[');
    s.minimum = number("the minimum");
    expect_punct('|');
    s.maximum = number("the maximum");
    expect_punct(']');
    s.unit = std::string(expect(Tok::String, "the unit string").text);
    s.receivers.emplace_back(expect(Tok::Ident, "a receiver").text);
    while (at_punct(',')) {
      advance();
      s.receivers.emplace_back(expect(Tok::Ident, "a receiver").text);
    }
    if (s.factor == 0.0) throw DbcError(file_, line, "signal '" + s.name + "' has factor 0");
    if (m.find_signal(s.name)) throw DbcError(file_, line, "message '" + m.name + "' defines signal '" + s.name + "' twice");
    if (s.is_multiplexer && std::any_of(m.signals.begin(), m.signals.end(), [](const Signal& o) { return o.is_multiplexer; }))
      throw DbcError(file_, line, "message '" + m.name + "' has two multiplexer signals");
    m.signals.push_back(std::move(s));
  }

  void parse_comment() {
    advance();
    if (cur_.kind == Tok::String) {  // a comment on the network
      advance();
    } else {
      const std::string kind(expect(Tok::Ident, "BO_, SG_, BU_ or EV_").text);
      const std::size_t line = cur_.line;
      if (kind == "BO_") {
        Message* m = message_by_id(unsigned_integer("message id", 0xFFFFFFFFull), line);
        m->comment = std::string(expect(Tok::String, "the comment").text);
      } else if (kind == "SG_") {
        Message* m = message_by_id(unsigned_integer("message id", 0xFFFFFFFFull), line);
        Signal* s = signal_by_name(*m, expect(Tok::Ident, "the signal name").text, line);
        s->comment = std::string(expect(Tok::String, "the comment").text);
      } else if (kind == "BU_" || kind == "EV_") {
        (void)expect(Tok::Ident, "a name");
        (void)expect(Tok::String, "the comment");
      } else {
        throw error("CM_ on an unknown object '" + kind + "'");
      }
    }
    expect_punct(';');
  }

  void parse_attribute() {
    const std::size_t line = cur_.line;
    advance();
    const std::string name(expect(Tok::String, "the attribute name").text);
    Message* target = nullptr;
    if (cur_.kind == Tok::Ident) {
      const std::string kind(cur_.text);
      advance();
      if (kind == "BO_") {
        target = message_by_id(unsigned_integer("message id", 0xFFFFFFFFull), line);
      } else if (kind == "SG_") {
        Message* m = message_by_id(unsigned_integer("message id", 0xFFFFFFFFull), line);
        (void)signal_by_name(*m, expect(Tok::Ident, "the signal name").text, line);
      } else if (kind == "BU_" || kind == "EV_") {
        (void)expect(Tok::Ident, "a name");
      } else {
        throw DbcError(file_, line, "BA_ on an unknown object '" + kind + "'");
      }
    }
    double value = std::numeric_limits<double>::quiet_NaN();
    if (cur_.kind == Tok::Number) value = number("the attribute value");
    else if (cur_.kind == Tok::String || cur_.kind == Tok::Ident) advance();
    else throw error("expected the value of attribute '" + name + "'");
    expect_punct(';');
    if (name == "GenMsgCycleTime" && target) {
      if (!(value >= 0.0 && value <= 3.6e6)) throw DbcError(file_, line, "GenMsgCycleTime must be in 0..3600000 ms");
      if (value > 0.0) target->cycle_time = value * 1e-3;  // [ms] -> [s]; 0 means "not cyclic"
    } else {
      ++db_.skipped["BA_ " + name];
    }
  }

  void parse_value_table() {
    const std::size_t line = cur_.line;
    advance();
    if (cur_.kind == Tok::Ident) {  // VAL_ on an environment variable
      ++db_.skipped["VAL_ (environment variable)"];
      while (cur_.kind != Tok::End && !at_punct(';')) advance();
      expect_punct(';');
      return;
    }
    Message* m = message_by_id(unsigned_integer("message id", 0xFFFFFFFFull), line);
    Signal* s = signal_by_name(*m, expect(Tok::Ident, "the signal name").text, line);
    s->value_table.clear();
    while (cur_.kind == Tok::Number) {
      const std::int64_t v = signed_integer("table value");
      s->value_table.emplace_back(v, std::string(expect(Tok::String, "the value's description").text));
      if (s->value_table.size() > 4096) throw DbcError(file_, line, "value table of '" + s->name + "' has over 4096 entries");
    }
    expect_punct(';');
  }

  void parse_valtype() {
    const std::size_t line = cur_.line;
    advance();
    Message* m = message_by_id(unsigned_integer("message id", 0xFFFFFFFFull), line);
    Signal* s = signal_by_name(*m, expect(Tok::Ident, "the signal name").text, line);
    if (at_punct(':')) advance();
    const std::uint64_t t = unsigned_integer("the value type (0, 1 or 2)", 2);
    s->value_type = t == 1 ? ValueType::Float32 : t == 2 ? ValueType::Float64 : ValueType::Integer;
    expect_punct(';');
  }

  /// Whole-database checks: what a codec needs to be right.
  void validate() {
    std::set<std::pair<std::uint32_t, bool>> ids;
    std::set<std::string> names;
    for (const Message& m : db_.messages) {
      if (!names.insert(m.name).second) throw DbcError(file_, m.line, "message name '" + m.name + "' is defined twice");
      if (m.pseudo) continue;
      if (!ids.insert({m.id, m.extended}).second) throw DbcError(file_, m.line, "message id " + std::to_string(m.id) + " is defined twice");
      std::vector<const Signal*> owner(64, nullptr);
      for (const Signal& s : m.signals) {
        if (s.value_type == ValueType::Float32 && s.length != 32)
          throw DbcError(file_, s.line, "signal '" + s.name + "' is a float32 but has " + std::to_string(s.length) + " bits");
        if (s.value_type == ValueType::Float64 && s.length != 64)
          throw DbcError(file_, s.line, "signal '" + s.name + "' is a float64 but has " + std::to_string(s.length) + " bits");
        const auto bits = field_bits(s.start_bit, s.length, s.order, m.dlc);
        if (bits.empty())
          throw DbcError(file_, s.line, "signal '" + s.name + "' (start bit " + std::to_string(s.start_bit) + ", " + std::to_string(s.length) +
                                            " bits) does not fit in message '" + m.name + "' of " + std::to_string(m.dlc) + " bytes");
        const auto [lo, hi] = physical_range(s);
        if (!(lo <= hi))
          throw DbcError(file_, s.line, "signal '" + s.name + "': its range [" + std::to_string(s.minimum) + ", " + std::to_string(s.maximum) +
                                            "] and the values its bits can carry do not overlap");
        for (std::uint16_t b : bits) {
          const Signal* o = owner[b];
          // Signals of different multiplexed groups share bits by design.
          const bool exclusive = o && o->mux_value && s.mux_value && *o->mux_value != *s.mux_value;
          if (o && !exclusive)
            throw DbcError(file_, s.line, "signal '" + s.name + "' overlaps signal '" + o->name + "' at bit " + std::to_string(b) + " of message '" + m.name + "'");
          owner[b] = &s;
        }
      }
      const bool has_mux = std::any_of(m.signals.begin(), m.signals.end(), [](const Signal& s) { return s.is_multiplexer; });
      for (const Signal& s : m.signals)
        if (s.mux_value && !has_mux)
          throw DbcError(file_, s.line, "signal '" + s.name + "' is multiplexed but message '" + m.name + "' has no multiplexer (M)");
    }
  }

  Lexer lex_;
  const std::string& file_;
  const DbcReadSettings& s_;
  Token cur_;
  Database db_;
  std::vector<std::uint64_t> entries_;  ///< each message's id as written (bit 31 included), for CM_/BA_/VAL_
};

}  // namespace

Database parse_dbc(std::string_view text, const std::string& file, const DbcReadSettings& s) {
  if (text.size() > s.max_file_bytes)
    throw DbcError(file, 0, "file is " + std::to_string(text.size()) + " bytes; the limit is " + std::to_string(s.max_file_bytes));
  if (text.size() >= 3 && static_cast<unsigned char>(text[0]) == 0xEF && static_cast<unsigned char>(text[1]) == 0xBB &&
      static_cast<unsigned char>(text[2]) == 0xBF)
    text.remove_prefix(3);  // a UTF-8 byte-order mark, as Windows editors write it
  return Parser(text, file, s).run();
}

Database load_dbc(const std::string& path, const DbcReadSettings& s) {
  // The library's bounded reader: a regular file only, its size checked before it is read.
  std::string text;
  try {
    text = read_bounded(path, "DBC file", FileLimits{s.max_file_bytes, FileLimits{}.max_line_length});
  } catch (const InputError& e) {
    throw DbcError(path, 0, e.what());
  }
  return parse_dbc(text, path, s);
}

}  // namespace ars::can
