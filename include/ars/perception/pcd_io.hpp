#pragma once
/// @file pcd_io.hpp
/// Reads and writes PCD v0.7 files (the Point Cloud Library's format; "The PCD (Point Cloud Data)
/// file format", pointclouds.org documentation) without PCL: a text header (VERSION, FIELDS,
/// SIZE, TYPE, COUNT, WIDTH, HEIGHT, VIEWPOINT, POINTS, DATA, in that order, '#' comments) and the
/// points as DATA ascii (one point a line, values separated by spaces) or DATA binary (the points'
/// fields packed in FIELDS order, little-endian, as PCL writes them on x86 and ARM).
///
/// Written: fields x y z intensity, each F 4 (float), WIDTH = POINTS, HEIGHT 1, VIEWPOINT the
/// identity. ASCII values are written in the shortest form that reads back to the same float
/// (std::to_chars), so both encodings round-trip exactly; a non-finite value is written as nan.
///
/// Read: any field list that holds x, y and z (each F 4 or F 8, COUNT 1) and optionally
/// intensity (F, I or U of any size, COUNT 1); other fields (rgb, ring, time, normals, ...) of any
/// TYPE / SIZE / COUNT are skipped. Points with a non-finite x, y or z (PCL's NaN points of an
/// organised cloud) are dropped and counted. DATA binary_compressed (LZF) is refused by name.
/// Reads are bounded (ars/core/bounded_io.hpp): only a regular file of at most max_bytes, header
/// lines of at most 4096 characters and at most 64 of them, at most 64 fields and max_points
/// points, every count checked before anything is allocated for it, and the binary block read
/// to exactly its declared size. Every error is an ars::ParseError naming the file, the line
/// (for the binary block: the DATA line) and what is wrong. Setup-time only: these allocate and
/// throw.
#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <istream>
#include <limits>
#include <ostream>
#include <span>
#include <string>
#include <string_view>
#include <system_error>
#include <utility>
#include <vector>

#include "ars/core/bounded_io.hpp"
#include "ars/core/error.hpp"
#include "ars/core/range_check.hpp"

namespace ars::perception {

/// A map point as PCD files carry it (PCL's PointXYZI layout). [m] in the file's frame.
struct PcdPoint {
  float x = 0.0f, y = 0.0f, z = 0.0f;  ///< [m]
  float intensity = 0.0f;              ///< [-] reflectance estimate, as the sensor reports it
};

enum class PcdData : std::uint8_t { Ascii, Binary };

[[nodiscard]] inline const char* to_string(PcdData d) { return d == PcdData::Ascii ? "ascii" : "binary"; }

struct PcdReadSettings {
  std::size_t max_points = std::size_t{1} << 27;  ///< POINTS at most (1 .. 2^28)
  std::uintmax_t max_bytes = std::uintmax_t{1} << 31;  ///< file size at most [bytes] (64 .. 2^31)

  void check(RangeCheck& rc, const std::string& prefix = {}) const {
    rc((prefix + "max_points").c_str(), static_cast<double>(max_points), 1.0, 268435456.0)(
        (prefix + "max_bytes").c_str(), static_cast<double>(max_bytes), 64.0, 2147483648.0, "bytes");
  }
  void validate() const {
    RangeCheck rc;
    check(rc);
    if (!rc.ok()) throw InputError("PcdReadSettings: " + rc.errors());
  }
};

struct PcdCloud {
  std::vector<PcdPoint> points;  ///< the finite points, in file order
  bool has_intensity = false;    ///< the file had an intensity field (else intensity is 0)
  std::size_t width = 0, height = 0;  ///< as declared
  std::size_t declared_points = 0;    ///< POINTS
  std::size_t non_finite = 0;         ///< points dropped for a non-finite x, y or z
  PcdData data = PcdData::Binary;
  std::string fields;  ///< the FIELDS line's names, space-separated
};

namespace detail {

inline constexpr std::size_t kPcdMaxHeaderLine = 4096;
inline constexpr int kPcdMaxHeaderLines = 64;
inline constexpr std::size_t kPcdMaxFields = 64;

[[nodiscard]] inline std::vector<std::string_view> pcd_tokens(std::string_view line) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
    const std::size_t b = i;
    while (i < line.size() && line[i] != ' ' && line[i] != '\t') ++i;
    if (i > b) out.push_back(line.substr(b, i - b));
  }
  return out;
}

template <class T>
[[nodiscard]] inline bool pcd_parse(std::string_view s, T& v) {
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  return ec == std::errc() && ptr == s.data() + s.size();
}

struct PcdField {
  std::string name;
  char type = 'F';        ///< F, I or U
  std::size_t size = 4;   ///< bytes per value
  std::size_t count = 1;  ///< values
  std::size_t offset = 0; ///< byte offset in a binary point; value index in an ascii line
};

/// One little-endian value of `type`/`size` at p, as a double.
[[nodiscard]] inline double pcd_decode(const unsigned char* p, char type, std::size_t size) {
  std::uint64_t u = 0;  // the value's bits, assembled from the little-endian bytes
  for (std::size_t i = 0; i < size; ++i) u |= static_cast<std::uint64_t>(p[i]) << (8 * i);
  if (type == 'F') {
    if (size == 4) return static_cast<double>(std::bit_cast<float>(static_cast<std::uint32_t>(u)));
    return std::bit_cast<double>(u);
  }
  if (type == 'U') return static_cast<double>(u);
  const unsigned bits = static_cast<unsigned>(8 * size);
  if (bits < 64 && (u >> (bits - 1)) != 0) u |= ~std::uint64_t{0} << bits;  // sign-extend
  return static_cast<double>(static_cast<std::int64_t>(u));
}

inline void pcd_put_float(std::string& out, float v) {
  const auto u = std::bit_cast<std::uint32_t>(v);
  for (int i = 0; i < 4; ++i) out += static_cast<char>((u >> (8 * i)) & 0xFFu);  // little-endian
}

inline void pcd_put_ascii(std::string& out, float v) {
  if (!std::isfinite(v)) {
    out += "nan";
    return;
  }
  char buf[32];
  const auto [ptr, ec] = std::to_chars(buf, buf + sizeof buf, v);
  (void)ec;  // 32 characters always hold a float's shortest form
  out.append(buf, ptr);
}

}  // namespace detail

/// Writes `points` as PCD v0.7 (fields x y z intensity, F 4 each) to `out`.
inline void write_pcd(std::ostream& out, std::span<const PcdPoint> points, PcdData data) {
  std::string s;
  s += "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\n"
       "TYPE F F F F\nCOUNT 1 1 1 1\nWIDTH " +
       std::to_string(points.size()) + "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " + std::to_string(points.size()) +
       "\nDATA " + to_string(data) + "\n";
  out.write(s.data(), static_cast<std::streamsize>(s.size()));
  constexpr std::size_t kBlock = 1 << 14;  // points per write
  for (std::size_t b = 0; b < points.size(); b += kBlock) {
    s.clear();
    for (std::size_t i = b; i < std::min(points.size(), b + kBlock); ++i) {
      const PcdPoint& p = points[i];
      if (data == PcdData::Binary) {
        for (const float v : {p.x, p.y, p.z, p.intensity}) detail::pcd_put_float(s, v);
      } else {
        detail::pcd_put_ascii(s, p.x);
        s += ' ';
        detail::pcd_put_ascii(s, p.y);
        s += ' ';
        detail::pcd_put_ascii(s, p.z);
        s += ' ';
        detail::pcd_put_ascii(s, p.intensity);
        s += '\n';
      }
    }
    out.write(s.data(), static_cast<std::streamsize>(s.size()));
  }
}

/// Writes `points` to the file `path` (replacing it); throws InputError when it cannot.
inline void write_pcd(const std::filesystem::path& path, std::span<const PcdPoint> points, PcdData data) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw InputError("cannot open PCD file '" + path.string() + "' for writing");
  write_pcd(out, points, data);
  out.flush();
  if (!out) throw InputError("write error on PCD file '" + path.string() + "'");
}

/// Reads a PCD file from `in` (named `source` in errors). `available_bytes`: what the stream
/// holds from here, if known (a file's size), to refuse a binary block that cannot be there
/// before reserving for it.
[[nodiscard]] inline PcdCloud read_pcd(std::istream& in, const std::string& source, const PcdReadSettings& s = {},
                                       std::uintmax_t available_bytes = std::numeric_limits<std::uintmax_t>::max()) {
  s.validate();
  using detail::PcdField;
  PcdCloud cloud;
  BoundedLines lines(in, detail::kPcdMaxHeaderLine);
  std::string line;
  int line_no = 0;
  std::uintmax_t header_bytes = 0;
  const auto fail = [&](const std::string& what) { throw ParseError(source, line_no, what); };

  // The header: keyword lines in the v0.7 order.
  static constexpr const char* kKeys[] = {"VERSION", "FIELDS", "SIZE", "TYPE", "COUNT",
                                          "WIDTH",   "HEIGHT", "VIEWPOINT", "POINTS", "DATA"};
  std::vector<PcdField> fields;
  bool seen[10] = {};
  int last_key = -1;
  std::string data_kind;
  while (true) {
    if (!lines.next(line)) {
      if (line_no == 0) throw ParseError(source, 1, "empty file, expected a PCD header");
      throw ParseError(source, line_no, "the header ends without a DATA line");
    }
    ++line_no;
    header_bytes += line.size() + 1;
    if (lines.too_long()) fail("header line longer than " + std::to_string(detail::kPcdMaxHeaderLine) + " characters");
    if (line_no > detail::kPcdMaxHeaderLines)
      fail("more than " + std::to_string(detail::kPcdMaxHeaderLines) + " header lines without DATA");
    if (line.empty() || line[0] == '#') continue;
    const std::vector<std::string_view> tok = detail::pcd_tokens(line);
    if (tok.empty()) continue;
    int key = -1;
    for (int k = 0; k < 10; ++k)
      if (tok[0] == kKeys[k]) key = k;
    if (key < 0) fail("unknown header keyword '" + std::string(tok[0]) + "'");
    if (seen[key]) fail(std::string(kKeys[key]) + " given twice");
    if (key < last_key) fail(std::string(kKeys[key]) + " after " + kKeys[last_key] + " (PCD v0.7 fixes their order)");
    seen[key] = true;
    last_key = key;
    const std::size_t nv = tok.size() - 1;
    const auto need_per_field = [&](const char* what) {
      if (fields.empty()) fail(std::string(what) + " before FIELDS");
      if (nv != fields.size())
        fail(std::string(what) + " has " + std::to_string(nv) + " entries for " + std::to_string(fields.size()) +
             " fields");
    };
    const auto count = [&](std::string_view t, const char* what) {
      std::uint64_t v = 0;
      if (!detail::pcd_parse(t, v)) fail(std::string(what) + " '" + std::string(t) + "' is not a whole number");
      return v;
    };
    switch (key) {
      case 0:  // VERSION
        if (nv != 1 || (tok[1] != "0.7" && tok[1] != ".7"))
          fail("VERSION '" + (nv > 0 ? std::string(tok[1]) : std::string()) + "': only PCD v0.7 is read");
        break;
      case 1:  // FIELDS
        if (nv == 0) fail("FIELDS lists no field");
        if (nv > detail::kPcdMaxFields)
          fail("FIELDS lists " + std::to_string(nv) + " fields; the limit is " + std::to_string(detail::kPcdMaxFields));
        for (std::size_t i = 1; i <= nv; ++i) {
          for (const PcdField& f : fields)
            if (f.name == tok[i] && f.name != "_") fail("field '" + std::string(tok[i]) + "' listed twice");
          fields.push_back({std::string(tok[i])});
          cloud.fields += (i > 1 ? " " : "") + std::string(tok[i]);
        }
        break;
      case 2:  // SIZE
        need_per_field("SIZE");
        for (std::size_t i = 0; i < nv; ++i) {
          const std::uint64_t v = count(tok[i + 1], "SIZE");
          if (v != 1 && v != 2 && v != 4 && v != 8)
            fail("SIZE of field '" + fields[i].name + "' is " + std::to_string(v) + "; 1, 2, 4 or 8 bytes");
          fields[i].size = static_cast<std::size_t>(v);
        }
        break;
      case 3:  // TYPE
        need_per_field("TYPE");
        for (std::size_t i = 0; i < nv; ++i) {
          if (tok[i + 1] != "F" && tok[i + 1] != "I" && tok[i + 1] != "U")
            fail("TYPE of field '" + fields[i].name + "' is '" + std::string(tok[i + 1]) + "'; F, I or U");
          fields[i].type = tok[i + 1][0];
        }
        break;
      case 4:  // COUNT
        need_per_field("COUNT");
        for (std::size_t i = 0; i < nv; ++i) {
          const std::uint64_t v = count(tok[i + 1], "COUNT");
          if (v < 1 || v > 4096) fail("COUNT of field '" + fields[i].name + "' is " + std::to_string(v) + "; 1 .. 4096");
          fields[i].count = static_cast<std::size_t>(v);
        }
        break;
      case 5:  // WIDTH
      case 6:  // HEIGHT
        if (nv != 1) fail(std::string(kKeys[key]) + " needs one value");
        (key == 5 ? cloud.width : cloud.height) = static_cast<std::size_t>(count(tok[1], kKeys[key]));
        break;
      case 7:  // VIEWPOINT: 7 numbers, not used
        if (nv != 7) fail("VIEWPOINT needs 7 values (tx ty tz qw qx qy qz), got " + std::to_string(nv));
        for (std::size_t i = 1; i <= nv; ++i) {
          double v = 0.0;
          if (!detail::pcd_parse(tok[i], v) || !std::isfinite(v))
            fail("VIEWPOINT value '" + std::string(tok[i]) + "' is not a finite number");
        }
        break;
      case 8:  // POINTS
        if (nv != 1) fail("POINTS needs one value");
        cloud.declared_points = static_cast<std::size_t>(count(tok[1], "POINTS"));
        break;
      case 9:  // DATA
        if (nv != 1) fail("DATA needs one value (ascii or binary)");
        data_kind = std::string(tok[1]);
        break;
      default: break;
    }
    if (key == 9) break;
  }
  // What the header must hold, checked before reading any point.
  for (const int k : {0, 1, 2, 3, 5, 6})
    if (!seen[k]) fail(std::string("the header has no ") + kKeys[k] + " line");
  if (!seen[8]) cloud.declared_points = cloud.width * cloud.height;
  if (cloud.height != 0 && cloud.width > std::numeric_limits<std::size_t>::max() / cloud.height)
    fail("WIDTH x HEIGHT overflows");
  if (cloud.width * cloud.height != cloud.declared_points)
    fail("POINTS = " + std::to_string(cloud.declared_points) + " is not WIDTH x HEIGHT = " +
         std::to_string(cloud.width) + " x " + std::to_string(cloud.height));
  if (cloud.declared_points > s.max_points)
    fail("POINTS = " + std::to_string(cloud.declared_points) + "; the limit is max_points = " +
         std::to_string(s.max_points));
  if (data_kind == "binary_compressed") fail("DATA binary_compressed (LZF) is not supported; write ascii or binary");
  if (data_kind != "ascii" && data_kind != "binary") fail("DATA '" + data_kind + "': ascii or binary");
  cloud.data = data_kind == "ascii" ? PcdData::Ascii : PcdData::Binary;
  const PcdField* fx = nullptr;
  const PcdField* fy = nullptr;
  const PcdField* fz = nullptr;
  const PcdField* fi = nullptr;
  std::size_t point_bytes = 0, point_values = 0;
  for (PcdField& f : fields) {
    f.offset = cloud.data == PcdData::Binary ? point_bytes : point_values;
    point_bytes += f.size * f.count;
    point_values += f.count;
  }
  for (const PcdField& f : fields) {
    const PcdField** slot = f.name == "x" ? &fx : f.name == "y" ? &fy : f.name == "z" ? &fz : f.name == "intensity" ? &fi : nullptr;
    if (slot == nullptr) continue;
    if (f.count != 1) fail("field '" + f.name + "' has COUNT " + std::to_string(f.count) + "; 1 expected");
    if (slot != &fi && (f.type != 'F' || (f.size != 4 && f.size != 8)))
      fail("field '" + f.name + "' is " + std::string(1, f.type) + " " + std::to_string(f.size) + "; F 4 or F 8 expected");
    if (f.type == 'F' && f.size != 4 && f.size != 8)
      fail("field '" + f.name + "' is F " + std::to_string(f.size) + "; a float is 4 or 8 bytes");
    *slot = &f;
  }
  for (const auto& [f, name] : {std::pair{fx, "x"}, std::pair{fy, "y"}, std::pair{fz, "z"}})
    if (f == nullptr) fail("FIELDS '" + cloud.fields + "' has no " + name + " field");
  cloud.has_intensity = fi != nullptr;
  const std::size_t n = cloud.declared_points;
  const int data_line = line_no;

  if (cloud.data == PcdData::Binary) {
    const std::uintmax_t need = static_cast<std::uintmax_t>(n) * point_bytes;
    if (available_bytes != std::numeric_limits<std::uintmax_t>::max() && need > available_bytes - std::min(available_bytes, header_bytes))
      fail("POINTS = " + std::to_string(n) + " of " + std::to_string(point_bytes) + " bytes need " + std::to_string(need) +
           " bytes of binary data; the file holds " + std::to_string(available_bytes - std::min(available_bytes, header_bytes)));
    cloud.points.reserve(n);
    std::vector<unsigned char> buf;
    constexpr std::size_t kBlock = 1 << 14;  // points per read
    buf.resize(std::min(n, kBlock) * point_bytes);
    std::size_t done = 0;
    while (done < n) {
      const std::size_t m = std::min(kBlock, n - done);
      in.read(reinterpret_cast<char*>(buf.data()), static_cast<std::streamsize>(m * point_bytes));
      const auto got = static_cast<std::size_t>(in.gcount());
      if (got != m * point_bytes)
        throw ParseError(source, data_line,
                         "binary data ends after " + std::to_string(done + got / point_bytes) + " of " + std::to_string(n) +
                             " points");
      for (std::size_t i = 0; i < m; ++i) {
        const unsigned char* p = buf.data() + i * point_bytes;
        const double x = detail::pcd_decode(p + fx->offset, 'F', fx->size);
        const double y = detail::pcd_decode(p + fy->offset, 'F', fy->size);
        const double z = detail::pcd_decode(p + fz->offset, 'F', fz->size);
        if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z)) {
          ++cloud.non_finite;
          continue;
        }
        const double it = fi != nullptr ? detail::pcd_decode(p + fi->offset, fi->type, fi->size) : 0.0;
        cloud.points.push_back({static_cast<float>(x), static_cast<float>(y), static_cast<float>(z), static_cast<float>(it)});
      }
      done += m;
    }
    if (in.peek() != std::char_traits<char>::eof())
      throw ParseError(source, data_line, "data continues after the " + std::to_string(n) + " points POINTS declares");
    return cloud;
  }

  // ASCII: one point a line, point_values numbers.
  cloud.points.reserve(std::min<std::size_t>(n, std::size_t{1} << 20));  // grows with the lines read
  BoundedLines data_lines(in, std::max<std::size_t>(64, 64 * point_values));
  std::size_t done = 0;
  std::vector<std::string_view> tok;
  while (data_lines.next(line)) {
    ++line_no;
    if (data_lines.too_long()) fail("line longer than " + std::to_string(data_lines.max_line_length()) + " characters");
    tok = detail::pcd_tokens(line);
    if (tok.empty()) continue;
    if (done == n) fail("more than the " + std::to_string(n) + " points POINTS declares");
    if (tok.size() != point_values)
      fail("expected " + std::to_string(point_values) + " values (fields " + cloud.fields + "), got " +
           std::to_string(tok.size()));
    double v[4] = {0.0, 0.0, 0.0, 0.0};
    const PcdField* want[4] = {fx, fy, fz, fi};
    for (int k = 0; k < 4; ++k) {
      if (want[k] == nullptr) continue;
      const std::string_view t = tok[want[k]->offset];
      if (!detail::pcd_parse(t, v[k]))  // from_chars reads nan and inf too
        fail("field '" + want[k]->name + "': not a number: '" + std::string(t) + "'");
    }
    ++done;
    if (!std::isfinite(v[0]) || !std::isfinite(v[1]) || !std::isfinite(v[2])) {
      ++cloud.non_finite;
      continue;
    }
    cloud.points.push_back({static_cast<float>(v[0]), static_cast<float>(v[1]), static_cast<float>(v[2]),
                            static_cast<float>(v[3])});
  }
  if (in.bad()) throw InputError(source + ": read error");
  if (done != n)
    throw ParseError(source, line_no, "ascii data ends after " + std::to_string(done) + " of " + std::to_string(n) + " points");
  return cloud;
}

/// Reads the PCD file `path`: a regular file of at most s.max_bytes (ars::open_bounded).
[[nodiscard]] inline PcdCloud read_pcd(const std::filesystem::path& path, const PcdReadSettings& s = {}) {
  s.validate();
  std::ifstream in = open_bounded(path, "PCD file", FileLimits{s.max_bytes, detail::kPcdMaxHeaderLine});
  std::error_code ec;
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  return read_pcd(in, path.string(), s, ec ? std::numeric_limits<std::uintmax_t>::max() : size);
}

}  // namespace ars::perception
