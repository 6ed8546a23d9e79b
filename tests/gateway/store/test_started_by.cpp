// Doses say who started them (migration 8, issue 20): the gateway by default, the line once its bridge says so.
#include "feeder/store/json.hpp"
#include "store_test_util.hpp"

namespace feeder::store::test {
namespace {

TEST_F(StoreTest, ADoseIsTheGatewaysUntilTheLineSaysItStartedIt) {
    auto store = open();
    const auto id = store->create_dose(dose_template("D1", 250, kT0)).id;
    EXPECT_EQ(store->get_dose(id)->started_by, "gateway");
    EXPECT_TRUE(store->set_started_by_line(id));
    EXPECT_FALSE(store->set_started_by_line(id)) << "once is enough: nothing written the second time";
    EXPECT_EQ(store->get_dose(id)->started_by, "line");
    EXPECT_EQ(nlohmann::json(*store->get_dose(id))["started_by"], "line");
    EXPECT_THROW(store->set_started_by_line(id + 1000), StoreError) << "an unknown id";
}

}  // namespace
}  // namespace feeder::store::test
