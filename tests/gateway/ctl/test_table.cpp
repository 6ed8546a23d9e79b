// Table alignment and cell formatting: one-decimal masses, "-" for none, terminal-safe text.
#include <gtest/gtest.h>

#include "feeder/ctl/table.hpp"

using namespace feeder::ctl;

TEST(CtlTable, ColumnsAlignedTwoSpacesApartNumbersRight) {
    Table t({{"id"}, {"target_g", Align::kRight}, {"status"}});
    t.add_row({"d1", "120.0", "delivered"});
    t.add_row({"dispenser-10", "5.5", "running"});
    EXPECT_EQ(t.render(),
              "id            target_g  status\n"
              "d1               120.0  delivered\n"
              "dispenser-10       5.5  running\n");
}

TEST(CtlTable, NoTrailingBlanksAndShortRowsPadded) {
    Table t({{"a"}, {"b"}});
    t.add_row({"long value"});
    const std::string s = t.render();
    EXPECT_EQ(s, "a           b\nlong value\n");
}

TEST(CtlTable, Utf8NamesCountAsOneColumnPerCharacter) {
    Table t({{"name"}, {"x"}});
    t.add_row({"Ao Tôm", "1"});
    t.add_row({"Bassin", "2"});
    const std::string s = t.render();
    // both "x" cells start in the same terminal column although "Ao Tôm" has 7 bytes
    EXPECT_NE(s.find("Ao Tôm  1\n"), std::string::npos) << s;
    EXPECT_NE(s.find("Bassin  2\n"), std::string::npos) << s;
    EXPECT_EQ(display_width("Ao Tôm"), 6u);
}

TEST(CtlTable, ControlCharactersFromTheGatewayAreDefused) {
    EXPECT_EQ(sanitize("a\x1b[2Jb"), "a?[2Jb");
    EXPECT_EQ(sanitize("line1\nline2\tx"), "line1 line2 x");
    EXPECT_EQ(sanitize("x\xc2\x9b"
                       "31m"),
              "x?31m");  // C1 CSI
    EXPECT_EQ(sanitize("Tôm"), "Tôm");
    Table t({{"text"}});
    t.add_row({"\x1b]0;owned\x07"});
    EXPECT_EQ(t.render().find('\x1b'), std::string::npos);
}

TEST(CtlTable, MassesHaveOneDecimalAndNoneIsADash) {
    EXPECT_EQ(mass(json(120)), "120.0");
    EXPECT_EQ(mass(json(12.34)), "12.3");
    EXPECT_EQ(mass(json(119.96)), "120.0");
    EXPECT_EQ(mass(json(nullptr)), "-");
    EXPECT_EQ(mass(json()), "-");
    EXPECT_EQ(mass(json(-0.04)), "0.0");  // not "-0.0"
    EXPECT_EQ(mass(json(-1.26)), "-1.3");
}

TEST(CtlTable, CellsOfJsonValues) {
    EXPECT_EQ(cell(json(true)), "yes");
    EXPECT_EQ(cell(json(false)), "no");
    EXPECT_EQ(cell(json("")), "-");
    EXPECT_EQ(cell(json(42)), "42");
    EXPECT_EQ(cell(json::array({"jam", "low_hopper"})), "jam,low_hopper");
    EXPECT_EQ(cell(json::array()), "-");
    EXPECT_EQ(cell(json::object()), "-");
    EXPECT_EQ(joined(json::array({json{{"code", "jam"}}, "x"})), "jam,x");
    EXPECT_EQ(cell_field(json{{"a", 1}}, "b"), "-");
    EXPECT_EQ(cell_field(json(nullptr), "a"), "-");
    // invalid UTF-8 in an object must not throw from dump()
    EXPECT_NO_THROW(cell(json{{"k", std::string("\xff\xfe")}}));
}
