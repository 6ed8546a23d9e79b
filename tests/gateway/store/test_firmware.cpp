// Firmware images and roll-outs in the store (migration 12): an image kept once under its id, roll-outs rewritten and listed.
#include <nlohmann/json.hpp>

#include "store_test_util.hpp"

namespace feeder::store::test {
namespace {

TEST_F(StoreTest, FirmwareImageIsKeptOnceUnderItsId) {
    auto store = open();
    FirmwareImageRow row{"fw-0.3.0-1a2b3c4d", "46444150", R"({"id":"fw-0.3.0-1a2b3c4d","version":"0.3.0"})", 1000};
    EXPECT_TRUE(store->put_firmware_image(row));
    row.image_hex = "00";
    EXPECT_FALSE(store->put_firmware_image(row)) << "the same id: nothing changes";
    const auto got = store->get_firmware_image("fw-0.3.0-1a2b3c4d");
    ASSERT_TRUE(got.has_value());
    EXPECT_EQ(got->image_hex, "46444150");
    EXPECT_FALSE(store->get_firmware_image("fw-9.9.9-00000000").has_value());
    const auto list = store->list_firmware_images();
    ASSERT_EQ(list.size(), 1u);
    EXPECT_TRUE(list[0].image_hex.empty()) << "lists leave the bytes out";
    row.id = "fw-bad";
    row.image_hex = "abc";  // an odd number of hex digits is no image: not kept (OR IGNORE covers the CHECK)
    EXPECT_FALSE(store->put_firmware_image(row));
    EXPECT_FALSE(store->get_firmware_image("fw-bad").has_value());
}

TEST_F(StoreTest, RolloutsAreRewrittenAndTheActiveOnesListed) {
    auto store = open();
    const std::int64_t a = store->create_rollout(R"({"state":"running"})", 1000);
    const std::int64_t b = store->create_rollout(R"({"state":"running"})", 2000);
    EXPECT_GT(b, a);
    store->put_rollout(a, R"({"state":"done"})", false, 3000);
    EXPECT_EQ(nlohmann::json::parse(*store->get_rollout(a))["state"], "done");
    EXPECT_EQ(store->list_rollouts(true).size(), 1u);
    EXPECT_EQ(store->list_rollouts(false).size(), 2u);
    EXPECT_THROW(store->put_rollout(b + 10, "{}", false, 4000), StoreError);
    EXPECT_ANY_THROW(store->put_rollout(b, "not json", true, 4000));
    EXPECT_FALSE(store->get_rollout(b + 10).has_value());
}

}  // namespace
}  // namespace feeder::store::test
