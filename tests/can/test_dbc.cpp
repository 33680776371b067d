// The DBC reader on a hand-written fixture, on the public CAN1-INDY-V14 database, and on a table
// of malformed files, each of which must fail with the line and the fault named.
#include <catch2/catch.hpp>

#include <string>

#include "ars/can/codec.hpp"
#include "ars/can/dbc.hpp"
#include "can_test_util.hpp"

using namespace ars::can;

namespace {

// Intel and Motorola, signed, fractional factors, an extended id, a float, multiplexing, a
// multi-line comment, a value table and a cycle time.
const char* kFixture = R"(VERSION "fixture 1"

NS_ :
	NS_DESC_
	CM_
	BA_DEF_

BS_:

BU_: ECU1 ECU2

BO_ 291 speed: 8 ECU1
 SG_ v_long : 0|16@1- (0.01,0) [-327.68|327.67] "m/s" ECU2
 SG_ temp : 23|12@0+ (0.5,-40) [-40|2007.5] "degC" ECU2,ECU1
 SG_ flag : 63|1@0+ (1,0) [0|1] "" ECU2

BO_ 2566844926 ext_msg: 8 ECU2
 SG_ gain : 0|32@1- (1,0) [0|0] "" ECU1

BO_ 512 muxed: 8 ECU1
 SG_ page M : 0|8@1+ (1,0) [0|255] "" ECU2
 SG_ a m0 : 8|16@1+ (1,0) [0|0] "" ECU2
 SG_ b m1 : 8|16@1- (2,0) [0|0] "" ECU2

CM_ "the network";
CM_ BO_ 291 "speed report,
two lines";
CM_ SG_ 291 temp "coolant";
BA_DEF_ BO_ "GenMsgCycleTime" INT 0 10000;
BA_DEF_DEF_ "GenMsgCycleTime" 0;
BA_ "GenMsgCycleTime" BO_ 291 20;
VAL_ 291 flag 0 "off" 1 "on" ;
SIG_VALTYPE_ 2566844926 gain : 1;
)";

}  // namespace

TEST_CASE("dbc: the fixture's messages, signals, tables, comments and attributes", "[can][dbc]") {
  const Database db = parse_dbc(kFixture, "fixture.dbc");
  CHECK(db.version == "fixture 1");
  REQUIRE(db.messages.size() == 3);
  const Message& sp = db.at("speed");
  CHECK(sp.id == 291);
  CHECK_FALSE(sp.extended);
  CHECK(sp.dlc == 8);
  CHECK(sp.transmitter == "ECU1");
  REQUIRE(sp.cycle_time.has_value());
  CHECK(*sp.cycle_time == Approx(0.020));
  CHECK(sp.comment == "speed report,\ntwo lines");
  const Signal& v = *sp.find_signal("v_long");
  CHECK(v.start_bit == 0);
  CHECK(v.length == 16);
  CHECK(v.order == ByteOrder::Intel);
  CHECK(v.is_signed);
  CHECK(v.factor == 0.01);
  CHECK(v.minimum == -327.68);
  CHECK(v.unit == "m/s");
  const Signal& t = *sp.find_signal("temp");
  CHECK(t.order == ByteOrder::Motorola);
  CHECK_FALSE(t.is_signed);
  CHECK(t.offset == -40.0);
  CHECK(t.receivers == std::vector<std::string>{"ECU2", "ECU1"});
  CHECK(t.comment == "coolant");
  const Signal& fl = *sp.find_signal("flag");
  REQUIRE(fl.value_table.size() == 2);
  CHECK(fl.value_table[1] == std::pair<std::int64_t, std::string>{1, "on"});
  // 2566844926 = 0x80000000 | 0x18FEF1FE: the DBC's extended-id bit.
  const Message& ext = db.at("ext_msg");
  CHECK(ext.extended);
  CHECK(ext.id == 0x18FEF1FEu);
  CHECK(db.find(0x18FEF1FEu, true) == &ext);
  CHECK(db.find(0x18FEF1FEu, false) == nullptr);
  CHECK(ext.signals[0].value_type == ValueType::Float32);
  const Message& mx = db.at("muxed");
  CHECK(mx.signals[0].is_multiplexer);
  CHECK(mx.signals[1].mux_value == 0u);
  CHECK(mx.signals[2].mux_value == 1u);
  CHECK(db.skipped.at("NS_") == 1);
  CHECK(db.skipped.at("BU_") == 1);
  CHECK(db.skipped.at("BA_DEF_") == 1);
}

TEST_CASE("dbc: multiplexed groups share bits; only the selected one is coded", "[can][dbc]") {
  const Database db = parse_dbc(kFixture, "fixture.dbc");
  const MessageCodec mc(db.at("muxed"));
  CanFrame f;
  const double page1[] = {1.0, 0.0, -200.0};
  REQUIRE(mc.encode(page1, f).non_finite == 0);
  double out[3];
  std::uint64_t active = 0;
  REQUIRE(mc.decode(f, out, &active) == DecodeStatus::Ok);
  CHECK(active == 0b101);  // page and b; a is not in page 1
  CHECK(out[2] == -200.0);
  // The float signal: IEEE single bits, exact for a float-representable value.
  const MessageCodec ec(db.at("ext_msg"));
  const double g[] = {0.15625};
  REQUIRE(ec.encode(g, f).non_finite == 0);
  REQUIRE(ec.decode(f, out) == DecodeStatus::Ok);
  CHECK(out[0] == 0.15625);
  CHECK(f.extended);
}

TEST_CASE("dbc: CAN1-INDY-V14 loads with the messages the stack uses", "[can][dbc][indy]") {
  const Database* db = ars_test::indy_dbc();
  if (!db) {
    WARN("../shared/data/can/CAN1-INDY-V14.dbc absent: skipped");
    return;
  }
  CHECK(db->messages.size() == 48);
  std::size_t signals = 0;
  for (const auto& m : db->messages) signals += m.signals.size();
  CHECK(signals == 189);  // the file's " SG_" lines (its CM_ SG_ comments are not signals)
  // The README's table of ids.
  const std::pair<const char*, std::uint32_t> ids[] = {
      {"steering_cmd", 0x57A}, {"accelerator_cmd", 0x579}, {"brake_pressure_cmd", 0x578}, {"gear_shift_cmd", 0x57B},
      {"ct_report", 0x57C}, {"wheel_speed_report", 0x514}, {"pt_report_1", 0x53C}, {"pt_report_2", 0x53D},
      {"pt_report_3", 0x53F}, {"steering_report", 0x517}, {"brake_pressure_report", 0x515}, {"accelerator_report", 0x516},
      {"misc_report", 0x518}, {"diagnostic_report", 0x53E}, {"base_to_car_summary", 0x4B0}, {"base_to_car_timing", 0x4B8}};
  for (const auto& [name, id] : ids) {
    INFO(name);
    REQUIRE(db->find(name) != nullptr);
    CHECK(db->find(name)->id == id);
    CHECK(db->find(id) == db->find(name));
  }
  const Signal& steer = *db->at("steering_cmd").find_signal("steering_motor_ang_cmd");
  CHECK(steer.length == 11);
  CHECK(steer.is_signed);
  CHECK(steer.factor == 0.5);
  CHECK(db->at("pt_report_1").find_signal("engine_speed_rpm")->order == ByteOrder::Motorola);
  CHECK(db->at("ct_report").find_signal("ct_state_rolling_counter")->maximum == 9.0);
  const auto& table = db->at("pt_report_3").find_signal("driver_traction_aim_swicth_fbk")->value_table;
  REQUIRE(table.size() == 11);
  CHECK(table.front() == std::pair<std::int64_t, std::string>{-1, "Default"});
  CHECK(db->at("diagnostic_report").find_signal("rc_lost")->comment.find("HbFail") != std::string::npos);
  const Message& holder = db->messages.front();
  CHECK(holder.pseudo);
  CHECK(holder.name == "VECTOR__INDEPENDENT_SIG_MSG");
  CHECK(db->skipped.count("BA_DEF_") == 1);
}

TEST_CASE("dbc: malformed files fail with the line and the fault", "[can][dbc][errors]") {
  const std::string head = "VERSION \"\"\n\nBO_ 100 m: 8 E\n";
  struct Case {
    const char* name;
    std::string text;
    std::size_t line;
    const char* says;
  };
  const Case cases[] = {
      {"no colon", head + " SG_ a 0|8@1+ (1,0) [0|0] \"\" E\n", 4, "expected ':'"},
      {"byte order 2", head + " SG_ a : 0|8@2+ (1,0) [0|0] \"\" E\n", 4, "byte order"},
      {"no sign", head + " SG_ a : 0|8@1 (1,0) [0|0] \"\" E\n", 4, "sign"},
      {"past the DLC", "BO_ 100 m: 2 E\n SG_ a : 10|8@1+ (1,0) [0|0] \"\" E\n", 2, "does not fit"},
      {"Motorola past the DLC", "BO_ 100 m: 1 E\n SG_ a : 3|8@0+ (1,0) [0|0] \"\" E\n", 2, "does not fit"},
      {"overlap", head + " SG_ a : 0|8@1+ (1,0) [0|0] \"\" E\n SG_ b : 4|8@1+ (1,0) [0|0] \"\" E\n", 5, "overlaps signal 'a'"},
      {"duplicate id", head + "BO_ 100 n: 8 E\n", 4, "defined twice"},
      {"duplicate name", head + "BO_ 101 m: 8 E\n", 4, "defined twice"},
      {"duplicate signal", head + " SG_ a : 0|8@1+ (1,0) [0|0] \"\" E\n SG_ a : 8|8@1+ (1,0) [0|0] \"\" E\n", 5, "twice"},
      {"DLC 9", "BO_ 100 m: 9 E\n", 1, "CAN FD"},
      {"11-bit id over 0x7FF", "BO_ 2048 m: 8 E\n", 1, "11-bit range"},
      {"unterminated string", head + " SG_ a : 0|8@1+ (1,0) [0|0] \"deg E\n", 4, "unterminated"},
      {"comment on unknown id", head + "CM_ BO_ 7 \"x\";\n", 4, "no message with id 7"},
      {"value table on unknown signal", head + "VAL_ 100 zz 0 \"a\";\n", 4, "no signal 'zz'"},
      {"factor 0", head + " SG_ a : 0|8@1+ (0,0) [0|0] \"\" E\n", 4, "factor 0"},
      {"length 0", head + " SG_ a : 0|0@1+ (1,0) [0|0] \"\" E\n", 4, "length 0"},
      {"length 65", head + " SG_ a : 0|65@1+ (1,0) [0|0] \"\" E\n", 4, "signal length"},
      {"SG_ outside BO_", "VERSION \"\"\n SG_ a : 0|8@1+ (1,0) [0|0] \"\" E\n", 2, "outside a message"},
      {"bad cycle time", head + "BA_ \"GenMsgCycleTime\" BO_ 100 -5;\n", 4, "GenMsgCycleTime"},
      {"extended multiplexing", head + " SG_ a m1M : 0|8@1+ (1,0) [0|0] \"\" E\n", 4, "extended multiplexing"},
      {"muxed without multiplexer", head + " SG_ a m1 : 0|8@1+ (1,0) [0|0] \"\" E\n", 4, "no multiplexer"},
      {"float of 16 bits", head + " SG_ a : 0|16@1+ (1,0) [0|0] \"\" E\nSIG_VALTYPE_ 100 a : 1;\n", 4, "float32"},
      {"range the bits cannot carry", head + " SG_ a : 0|4@1+ (1,0) [100|200] \"\" E\n", 4, "do not overlap"},
      {"statement without ';'", head + "BA_DEF_ BO_ \"x\" INT 0 1\n", 4, "';'"},
      {"a number where a keyword goes", head + "42\n", 4, "expected a keyword"},
      {"bad factor", head + " SG_ a : 0|8@1+ (1e999,0) [0|0] \"\" E\n", 4, "bad number"},
      {"negative start bit", head + " SG_ a : -1|8@1+ (1,0) [0|0] \"\" E\n", 4, "start bit"},
  };
  for (const Case& c : cases) {
    INFO(c.name);
    try {
      (void)parse_dbc(c.text, "bad.dbc");
      FAIL("accepted");
    } catch (const DbcError& e) {
      const std::string what = e.what();
      INFO(what);
      CHECK(e.line() == c.line);
      CHECK(what.rfind("bad.dbc:" + std::to_string(c.line) + ": ", 0) == 0);
      CHECK(what.find(c.says) != std::string::npos);
    }
  }
}

TEST_CASE("dbc: limits and non-regular files are refused before parsing", "[can][dbc][errors]") {
  DbcReadSettings s;
  s.max_file_bytes = 64;
  CHECK_THROWS_WITH(parse_dbc(std::string(100, ' '), "big.dbc", s), Catch::Contains("limit is 64"));
  s = {};
  s.max_messages = 2;
  CHECK_THROWS_WITH(parse_dbc("BO_ 1 a: 8 E\nBO_ 2 b: 8 E\nBO_ 3 c: 8 E\n", "many.dbc", s), Catch::Contains("max_messages"));
  CHECK_THROWS_WITH(load_dbc("/dev/null"), Catch::Contains("not a regular file"));
  CHECK_THROWS_WITH(load_dbc("/no/such/file.dbc"), Catch::Contains("cannot open"));
  // A byte-order mark, as Windows tools write it, is accepted.
  CHECK(parse_dbc("\xEF\xBB\xBF" "BO_ 1 a: 8 E\n").messages.size() == 1);
}
