// libFuzzer target: farm config documents and merge patches; load_farm and apply_merge_patch must answer with a farm or errors.
//
// Input: one mode byte, then JSON text. Mode % 4: 0 a whole feeder-farm/1 document for load_farm; 1, 2, 3 an
// RFC 7396 patch onto config/farm-example.json at farm, pond or dispenser scope (the example's first pond or
// dispenser; mode bit 2 set: an id that does not exist). Promises checked (gateway/farm/include/feeder/farm/
// config.hpp): nothing throws; a refusal has at least one error and each error a message; an accepted farm is
// valid again as written out (load_farm(to_json(f)) gives f back).
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include <fstream>
#include <string>

#include "feeder/farm/config.hpp"

#define CHECK(c)                                                                                 \
    do {                                                                                         \
        if (!(c)) {                                                                              \
            fprintf(stderr, "fuzz_farm_config: invariant failed: %s (line %d)\n", #c, __LINE__); \
            abort();                                                                             \
        }                                                                                        \
    } while (0)

namespace {

using namespace feeder::farm;

const Farm& example() {
    static const Farm f = [] {
        LoadResult r = load_farm_file(FEEDER_FARM_EXAMPLE);
        CHECK(r.ok());
        return *r.farm;
    }();
    return f;
}

void check_errors(const std::vector<ConfigError>& errors) {
    CHECK(!errors.empty());
    for (const ConfigError& e : errors) CHECK(!e.message.empty());
}

void check_farm(const Farm& f) {
    const LoadResult again = load_farm(to_json(f));
    CHECK(again.ok());
    CHECK(*again.farm == f);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    if (size == 0) return 0;
    const uint8_t mode = data[0];
    const json doc = json::parse(reinterpret_cast<const char*>(data) + 1, reinterpret_cast<const char*>(data) + size,
                                 nullptr, false);
    if (doc.is_discarded()) return 0;  // not JSON: the API and the file loader refuse it before these functions
    if (mode % 4 == 0) {
        const LoadResult r = load_farm(doc);
        if (r.ok()) {
            CHECK(r.errors.empty());
            check_farm(*r.farm);
        } else {
            check_errors(r.errors);
        }
        return 0;
    }
    const Farm& f = example();
    const PatchScope scope = mode % 4 == 1   ? PatchScope::kFarm
                             : mode % 4 == 2 ? PatchScope::kPond
                                             : PatchScope::kDispenser;
    std::string id = scope == PatchScope::kPond ? f.ponds.at(0).id : f.dispensers.at(0).id;
    if ((mode & 4) != 0) id = "no-such-id";
    const EditResult r = apply_merge_patch(f, scope, id, doc);
    if (r.ok()) {
        CHECK(r.errors.empty());
        check_farm(*r.farm);
    } else {
        check_errors(r.errors);
    }
    return 0;
}
