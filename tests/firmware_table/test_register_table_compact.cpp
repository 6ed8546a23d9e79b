// The register table as the firmware image builds it (FEEDER_PROTO_NO_NAMES): compact array rows found by every element's address, reads and writes checked as with one row per element.
#include <gtest/gtest.h>

#include <cstdint>

#include "feeder/proto/registers.hpp"

#ifndef FEEDER_PROTO_NO_NAMES
#error "this test checks the firmware's table: build it with FEEDER_PROTO_NO_NAMES"
#endif

namespace {

namespace pr = feeder::proto;
const uint16_t kBatchFirst = pr::kBlocks[pr::kBlockSampleBatch].first;
const uint16_t kBatchWords = pr::kBlocks[pr::kBlockSampleBatch].words;

TEST(FirmwareRegisterTable, ArraysOutsideTheStagedBlocksAreOneRowFoundByEveryElement) {
    int compact = 0;
    for (size_t i = 0; i < pr::kHoldingRegisterCount; ++i) {
        const pr::RegisterInfo& r = pr::kHoldingRegisters[i];
        if (r.count == 1) continue;
        ++compact;
        EXPECT_EQ(pr::kBlocks[r.block].flags & pr::kStaged, 0) << "0x" << std::hex << r.address;
        for (uint16_t e = 0; e < r.count; ++e) {
            const uint16_t a = static_cast<uint16_t>(r.address + e * r.words);
            EXPECT_EQ(pr::find_holding(a), &r) << std::hex << a;
            EXPECT_EQ(pr::covering_holding(static_cast<uint16_t>(a + r.words - 1)), &r) << std::hex << a;
            if (r.words == 2) {
                EXPECT_EQ(pr::find_holding(static_cast<uint16_t>(a + 1)), nullptr) << std::hex << a;
            }
        }
        // the next row starts where the array ends
        if (i + 1 < pr::kHoldingRegisterCount) {
            EXPECT_LE(r.address + r.words * r.count, pr::kHoldingRegisters[i + 1].address);
        }
    }
    EXPECT_EQ(compact, 14) << "the sample batch's arrays and the update block's data";
    // staged arrays keep a row per element: kConfigFields indexes them
    EXPECT_EQ(pr::find_holding(pr::kRegBestP + 2)->address, pr::kRegBestP + 2);
    EXPECT_EQ(pr::find_holding(pr::kRegBestP + 2)->count, 1);
}

TEST(FirmwareRegisterTable, RequestsOverCompactRowsAreCheckedAsOverElements) {
    using pr::check_read;
    EXPECT_EQ(check_read(pr::kHolding, kBatchFirst, kBatchWords), pr::kExNone);
    EXPECT_EQ(check_read(pr::kHolding, pr::kRegSmpBPitch + 3, 2), pr::kExNone);
    EXPECT_EQ(check_read(pr::kHolding, pr::kRegSmpBLoadCounts + 2, 4), pr::kExNone);
    // a 32-bit element cut in two, at either end
    EXPECT_EQ(check_read(pr::kHolding, pr::kRegSmpBLoadCounts + 1, 2), pr::kExIllegalDataAddress);
    EXPECT_EQ(check_read(pr::kHolding, pr::kRegSmpBErrorMg + 2 * 7, 1), pr::kExIllegalDataAddress);
    EXPECT_EQ(check_read(pr::kHolding, pr::kRegSmpBErrorMg + 2 * 7, 2), pr::kExNone);
    // past the last element: unmapped
    EXPECT_EQ(check_read(pr::kHolding, pr::kRegSmpBErrorMg + 2 * 7, 3), pr::kExIllegalDataAddress);
    EXPECT_EQ(check_read(pr::kHolding, kBatchFirst, kBatchWords + 1), pr::kExIllegalDataAddress);
    // read-only
    EXPECT_EQ(pr::check_write(pr::kRegSmpBPitch, 1), pr::kExIllegalDataAddress);
    // an element's range is its array's
    const pr::RegisterInfo* duty = pr::find_holding(pr::kRegSmpBDuty + 5);
    ASSERT_NE(duty, nullptr);
    const uint16_t ok = 10000, bad = 10001;
    EXPECT_TRUE(pr::valid_value(*duty, &ok));
    EXPECT_FALSE(pr::valid_value(*duty, &bad));
}

}  // namespace
