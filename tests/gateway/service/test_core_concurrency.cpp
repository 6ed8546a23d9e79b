// GatewayCore from several threads at once: a request id makes one dose, a dispenser is busy with one dose at a time.
#include <gtest/gtest.h>

#include <atomic>
#include <functional>
#include <memory>
#include <thread>
#include <vector>

#include "feeder/service/core.hpp"
#include "service_fixture.hpp"

namespace feeder::service {
namespace {

using api::json;
using namespace feeder::service::testing;

class CoreConcurrency : public ::testing::Test {
protected:
    CoreConcurrency() {
        core = core_on(farm, clock, link);
        for (const char* bus : {"line-a", "line-b"})
            for (int u = 1; u <= 3; ++u) core->on_unit_state(ready_unit(bus, u));
        core->start();
    }
    // Runs f on 8 threads at once; returns how many calls did not throw.
    static int race(const std::function<void()>& f) {
        std::atomic<int> ok{0};
        std::vector<std::thread> threads;
        for (int i = 0; i < 8; ++i)
            threads.emplace_back([&] {
                try {
                    f();
                    ++ok;
                } catch (const api::ApiError&) {}
            });
        for (auto& t : threads) t.join();
        return ok;
    }

    FarmDir farm;
    FarmClock clock = FarmClock::manual(local("2026-12-14T05:50"));
    FakeLink link;
    std::unique_ptr<GatewayCore> core;
    api::Principal op{"operator", api::Role::kOperator};
};

TEST_F(CoreConcurrency, OneRequestIdSentAtOnceFromManyThreadsIsOneDose) {
    const json body = {{"dispenser", "d-a-inlet"}, {"target_g", 10}, {"request_id", "same"}};
    EXPECT_EQ(race([&] { core->create_manual_dose(body, op); }), 8) << "the repeats answer with the first dose";
    EXPECT_EQ(link.sent.size(), 1u);
}

TEST_F(CoreConcurrency, ADispenserIsBusyWithOneDoseWhoeverAsks) {
    const json body = {{"dispenser", "d-a-centre"}, {"target_g", 10}};
    EXPECT_EQ(race([&] { core->create_manual_dose(body, op); }), 1) << "the others are told it is busy";
    EXPECT_EQ(link.sent.size(), 1u);
}

TEST_F(CoreConcurrency, AMealAndItsResultsFromOtherThreadsEndDone) {
    clock.set_ms(local("2026-12-14T06:00") + 500);
    std::thread ticker([&] { core->tick(); });
    ticker.join();
    std::vector<bus::DoseRequest> sent;
    {
        std::lock_guard<std::mutex> g(link.mu);
        sent = link.sent;
    }
    ASSERT_FALSE(sent.empty());
    std::vector<std::thread> results;
    for (const auto& r : sent) results.emplace_back([&, r] { core->on_dose_result(result_of(r)); });
    std::thread reader([&] {
        for (int i = 0; i < 20; ++i) core->get_farm();
    });
    for (auto& t : results) t.join();
    reader.join();
    // the page is held by name: a range-for over a temporary's member reads freed memory (ASan found it)
    const json meals = core->list_meals(api::ListQuery{});
    ASSERT_FALSE(meals["items"].empty());
    for (const auto& m : meals["items"]) EXPECT_EQ(m["status"], "done") << m.dump();
}

}  // namespace
}  // namespace feeder::service
