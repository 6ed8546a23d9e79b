// Webhooks (issue 14) and timed pauses (finding 9): signing, backoff, matching, the sender's queue and retries, the core's wiring.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "feeder/farm/config.hpp"
#include "feeder/service/core.hpp"
#include "feeder/service/webhooks.hpp"
#include "service_fixture.hpp"

namespace feeder::service {
namespace {

namespace fs = std::filesystem;
using api::json;
using testing::FakeLink;
using testing::local;
using namespace std::chrono_literals;

// What a fake receiver was sent, and what it answers: `fail_first` 500s, then 200.
struct Receiver {
    struct Got {
        std::string target, body;
        std::map<std::string, std::string> headers;
    };
    std::mutex mu;
    std::vector<Got> got;
    int fail_first = 0;
    WebhookPostFn fn() {
        return [this](const farm::HttpUrl& url, const WebhookHeaders& h, const std::string& body, std::int64_t) {
            std::lock_guard<std::mutex> g(mu);
            Got x{url.target, body, {}};
            for (const auto& [k, v] : h) x.headers[k] = v;
            got.push_back(x);
            WebhookHttpResult r;
            r.status = static_cast<int>(got.size()) <= fail_first ? 500 : 200;
            return r;
        };
    }
    std::vector<Got> all() {
        std::lock_guard<std::mutex> g(mu);
        return got;
    }
};

template <class F>
bool eventually(F f, std::chrono::milliseconds limit = 10s) {
    const auto end = std::chrono::steady_clock::now() + limit;
    while (std::chrono::steady_clock::now() < end) {
        if (f()) return true;
        std::this_thread::sleep_for(10ms);
    }
    return f();
}

// ---- pure parts ---------------------------------------------------------------------------------------------

// RFC 4231, test case 2 (a key shorter than the block) and test case 6 (a key longer than the block).
TEST(WebhookSigning, HmacSha256MatchesTheRfc4231Vectors) {
    EXPECT_EQ(hmac_sha256_hex("Jefe", "what do ya want for nothing?"),
              "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843");
    EXPECT_EQ(hmac_sha256_hex(std::string(131, '\xaa'), "Test Using Larger Than Block-Size Key - Hash Key First"),
              "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54");
}

TEST(WebhookSigning, TheSignatureCoversTheTimestampAndTheExactBody) {
    const std::string body = R"({"id":"evt-1-raised"})";
    const std::string sig = webhook_signature("0123456789abcdef", 1766650000, body);
    EXPECT_EQ(sig, "sha256=" + hmac_sha256_hex("0123456789abcdef", "1766650000." + body));
    EXPECT_NE(sig, webhook_signature("0123456789abcdef", 1766650001, body)) << "another time, another signature";
    EXPECT_NE(sig, webhook_signature("0123456789abcdef", 1766650000, body + " ")) << "one byte more";
    EXPECT_NE(sig, webhook_signature("0123456789abcdeF", 1766650000, body)) << "another secret";
}

TEST(WebhookBackoff, DoublesFromTheFirstDelay) {
    std::vector<std::int64_t> got;
    for (int a = 1; a <= 7; ++a) got.push_back(webhook_retry_delay_ms(a, 1000));
    EXPECT_EQ(got, (std::vector<std::int64_t>{1000, 2000, 4000, 8000, 16000, 32000, 64000}));
    EXPECT_EQ(webhook_retry_delay_ms(1, 250), 250);
    EXPECT_EQ(webhook_retry_delay_ms(3, 250), 1000);
}

store::EventRecord event(store::Severity sev, const std::string& kind) {
    store::EventRecord e;
    e.id = 7;
    e.severity = sev;
    e.kind = kind;
    e.at_ms = 1'766'650'000'000;
    return e;
}

TEST(WebhookMatching, AlarmsByTheirChangeAndEventsByTheirKind) {
    const auto alarm = event(store::Severity::kAlarm, "unit_offline");
    const auto warn = event(store::Severity::kWarning, "meal_short");
    const std::vector<std::string> alarms = farm::default_webhook_events();
    EXPECT_TRUE(webhook_matches(alarms, alarm, EventChange::kRaised));
    EXPECT_TRUE(webhook_matches(alarms, alarm, EventChange::kCleared));
    EXPECT_TRUE(webhook_matches(alarms, alarm, EventChange::kAcked));
    EXPECT_FALSE(webhook_matches(alarms, alarm, EventChange::kUnchanged));
    EXPECT_FALSE(webhook_matches(alarms, warn, EventChange::kRaised)) << "a warning is not an alarm";
    EXPECT_TRUE(webhook_matches({"meal_short"}, warn, EventChange::kRaised));
    EXPECT_FALSE(webhook_matches({"meal_short"}, warn, EventChange::kAcked)) << "only an alarm's ack is sent";
    EXPECT_TRUE(webhook_matches({"unit_offline"}, alarm, EventChange::kRaised));
    EXPECT_FALSE(webhook_matches({"unit_offline"}, alarm, EventChange::kCleared));
    EXPECT_TRUE(webhook_matches({"alarm.*"}, alarm, EventChange::kCleared));
    EXPECT_FALSE(webhook_matches({"alarm.cleared"}, alarm, EventChange::kRaised));
    EXPECT_EQ(webhook_type(alarm, EventChange::kAcked), "alarm.acknowledged");
    EXPECT_EQ(webhook_type(warn, EventChange::kRaised), "event");
}

TEST(WebhookConfig, EveryBadFieldIsNamedWithWhatToFix) {
    json doc = json::parse(std::ifstream(std::string(FEEDER_CONFIG_DIR) + "/farm-example.json"));
    doc["webhooks"] =
        json::array({{{"id", "ok-one"}, {"url", "http://10.0.0.5:8080/hook"}, {"secret", "0123456789abcdef0123"}},
                     {{"id", "Bad Id"},
                      {"url", "https://example.org/x"},
                      {"secret", "short"},
                      {"events", {"alarm.raised", "meal_done"}}},
                     {{"id", "ok-one"}, {"url", "ftp://x"}, {"secret", "0123456789abcdef0123"}, {"colour", "red"}}});
    const auto r = farm::load_farm(doc);
    ASSERT_FALSE(r.ok());
    std::map<std::string, std::string> by;
    for (const auto& e : r.errors) by[e.pointer] = e.message;
    EXPECT_TRUE(by.count("/webhooks/1/id")) << "slug";
    EXPECT_NE(by["/webhooks/1/url"].find("https is not supported"), std::string::npos) << by["/webhooks/1/url"];
    EXPECT_NE(by["/webhooks/1/secret"].find("16-256"), std::string::npos);
    EXPECT_NE(by["/webhooks/1/events/1"].find("meal_done"), std::string::npos);
    EXPECT_TRUE(by.count("/webhooks/2/id")) << "duplicate";
    EXPECT_NE(by["/webhooks/2/url"].find("http://"), std::string::npos);
    EXPECT_TRUE(by.count("/webhooks/2/colour")) << "unknown key";
    EXPECT_FALSE(by.count("/webhooks/0/url"));
    // a good one round-trips through the document the store keeps
    doc["webhooks"] = json::array({doc["webhooks"][0]});
    const auto ok = farm::load_farm(doc);
    ASSERT_TRUE(ok.ok());
    ASSERT_EQ(ok.farm->webhooks.size(), 1u);
    EXPECT_EQ(ok.farm->webhooks[0].events, farm::default_webhook_events());
    EXPECT_EQ(*farm::load_farm(farm::to_json(*ok.farm)).farm, *ok.farm);
}

// ---- the sender on a store ------------------------------------------------------------------------------

class SenderTest : public ::testing::Test {
protected:
    SenderTest() {
        std::string tmpl = (fs::temp_directory_path() / "feeder-webhooks-XXXXXX").string();
        if (!mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp");
        dir = tmpl;
        open();
        store::WebhookEndpoint e;
        e.id = "ops";
        e.url = "http://127.0.0.1:9/hook";
        e.secret = "a-secret-of-20-chars";
        e.events = farm::default_webhook_events();
        store->add_webhook(e);
    }
    ~SenderTest() override {
        store.reset();
        fs::remove_all(dir);
    }
    void open() { store = store::Store::open((dir / "gateway.db").string()); }
    WebhookOptions fast() const {
        WebhookOptions o;
        o.first_retry_ms = 20;
        o.max_attempts = 3;
        o.farm_name = "Test farm";
        return o;
    }
    fs::path dir;
    std::unique_ptr<store::Store> store;
};

TEST_F(SenderTest, AFailedDeliveryIsRetriedAndEveryAttemptRecorded) {
    Receiver rx;
    rx.fail_first = 2;
    WebhookSender s(*store, fast(), rx.fn());
    s.start();
    EXPECT_EQ(s.offer(event(store::Severity::kAlarm, "unit_offline"), EventChange::kRaised), 1);
    ASSERT_TRUE(eventually([&] { return rx.all().size() == 3; })) << rx.all().size();
    ASSERT_TRUE(eventually([&] { return store->queued_webhooks() == 0; }));
    const auto got = rx.all();
    // the same bytes every time, signed for the time of each attempt
    for (std::size_t i = 0; i < got.size(); ++i) {
        EXPECT_EQ(got[i].body, got[0].body);
        EXPECT_EQ(got[i].headers.at("X-Feeder-Attempt"), std::to_string(i + 1));
        const std::int64_t ts = std::stoll(got[i].headers.at("X-Feeder-Timestamp"));
        EXPECT_EQ(got[i].headers.at("X-Feeder-Signature"), webhook_signature("a-secret-of-20-chars", ts, got[i].body));
    }
    const json body = json::parse(got[0].body);
    EXPECT_EQ(body["type"], "alarm.raised");
    EXPECT_EQ(body["id"], "evt-7-raised");
    EXPECT_EQ(body["event"]["kind"], "unit_offline");
    const auto page = store->list_webhook_deliveries("ops", 10);
    ASSERT_EQ(page.items.size(), 3u);
    EXPECT_EQ(page.items[0].outcome, "delivered");  // newest first
    EXPECT_EQ(page.items[1].outcome, "retry");
    EXPECT_EQ(page.items[1].status_code, 500);
    EXPECT_EQ(page.items[2].attempt, 1);
}

TEST_F(SenderTest, TheLastFailedAttemptGivesUpAndSaysSo) {
    Receiver rx;
    rx.fail_first = 100;
    WebhookSender s(*store, fast(), rx.fn());
    s.start();
    s.offer(event(store::Severity::kAlarm, "unit_fault"), EventChange::kCleared);
    ASSERT_TRUE(eventually([&] { return store->queued_webhooks() == 0 && rx.all().size() == 3; }));
    std::this_thread::sleep_for(100ms);
    EXPECT_EQ(rx.all().size(), 3u) << "bounded: max_attempts";
    const auto page = store->list_webhook_deliveries("ops", 10);
    ASSERT_EQ(page.items.size(), 3u);
    EXPECT_EQ(page.items[0].outcome, "gave_up");
    EXPECT_NE(page.items[0].error.find("given up"), std::string::npos) << page.items[0].error;
    EXPECT_EQ(s.stats().given_up, 1u);
}

TEST_F(SenderTest, WhatWasQueuedSurvivesARestart) {
    {
        WebhookSender s(*store, fast(),
                        [](auto&&...) -> WebhookHttpResult { throw std::runtime_error("not reached"); });
        s.offer(event(store::Severity::kAlarm, "stop_all"), EventChange::kRaised);  // never started: stays queued
        EXPECT_EQ(s.offer(event(store::Severity::kAlarm, "stop_all"), EventChange::kRaised), 0) << "queued once";
    }
    store.reset();
    open();  // the gateway again
    ASSERT_EQ(store->queued_webhooks(), 1u);
    Receiver rx;
    WebhookSender s(*store, fast(), rx.fn());
    s.start();
    ASSERT_TRUE(eventually([&] { return rx.all().size() == 1; }));
    EXPECT_EQ(json::parse(rx.all()[0].body)["event"]["kind"], "stop_all");
}

TEST_F(SenderTest, ADisabledEndpointIsSentNothing) {
    auto e = *store->get_webhook("ops");
    e.enabled = false;
    store->update_webhook(e);
    Receiver rx;
    WebhookSender s(*store, fast(), rx.fn());
    s.start();
    EXPECT_EQ(s.offer(event(store::Severity::kAlarm, "unit_offline"), EventChange::kRaised), 0);
    std::this_thread::sleep_for(100ms);
    EXPECT_TRUE(rx.all().empty());
}

// ---- through the core ---------------------------------------------------------------------------------

class CoreHookTest : public ::testing::Test {
protected:
    std::unique_ptr<GatewayCore> make() {
        json doc = json::parse(std::ifstream(dir / "farm.json"));
        doc["webhooks"] = json::array({{{"id", "night-shift"},
                                        {"url", "http://127.0.0.1:9/alarms"},
                                        {"secret", "night-shift-secret-0123"},
                                        {"events", {"alarm.*", "gateway_started"}}}});
        std::ofstream(dir / "farm.json") << doc.dump();
        CoreOptions o;
        o.config_path = dir / "farm.json";
        o.data_dir = dir / "data";
        o.clock = clock;
        o.webhook_first_retry_ms = 20;
        o.webhook_post = rx.fn();
        auto c = std::make_unique<GatewayCore>(o);
        c->set_link(&link);
        return c;
    }
    static void all_online(GatewayCore& c) {
        for (const char* bus : {"line-a", "line-b"})
            for (int u = 1; u <= 3; ++u) c.on_unit_state(testing::ready_unit(bus, u));
    }
    std::vector<json> bodies() {
        std::vector<json> out;
        for (const auto& g : rx.all()) out.push_back(json::parse(g.body));
        return out;
    }
    bool sent(const std::string& type, const std::string& kind) {
        for (const auto& b : bodies())
            if (b["type"] == type && (b["event"].is_null() ? kind.empty() : b["event"]["kind"] == kind)) return true;
        return false;
    }

    testing::FarmDir farm;
    const fs::path& dir = farm.dir;
    FarmClock clock = FarmClock::manual(local("2026-12-14T05:50"));
    FakeLink link;
    Receiver rx;
    api::Principal op{"operator", api::Role::kOperator};
    api::Principal admin{"admin", api::Role::kAdmin};
};

TEST_F(CoreHookTest, AnAlarmRaisedAcknowledgedAndClearedReachesTheEndpoint) {
    rx.fail_first = 1;  // the first delivery (gateway_started) is retried
    auto c = make();
    all_online(*c);
    c->start();
    auto down = testing::ready_unit("line-a", 2);
    down.online = false;
    c->on_unit_state(down);
    ASSERT_TRUE(eventually([&] { return sent("alarm.raised", "unit_offline"); })) << rx.all().size();
    std::int64_t id = 0;
    for (const auto& b : bodies())
        if (b["type"] == "alarm.raised") id = b["event"]["id"].get<std::int64_t>();
    c->ack_event(id, op);
    c->ack_event(id, op);  // a repeat sends nothing more
    c->on_unit_state(testing::ready_unit("line-a", 2));
    ASSERT_TRUE(eventually([&] { return sent("alarm.cleared", "unit_offline"); }));
    ASSERT_TRUE(eventually([&] { return sent("alarm.acknowledged", "unit_offline"); }));
    EXPECT_TRUE(sent("event", "gateway_started"));
    int acks = 0;
    for (const auto& b : bodies()) acks += b["type"] == "alarm.acknowledged";
    EXPECT_EQ(acks, 1);
    for (const auto& g : rx.all()) {
        EXPECT_EQ(g.target, "/alarms");
        EXPECT_EQ(g.headers.at("X-Feeder-Signature"),
                  webhook_signature("night-shift-secret-0123", std::stoll(g.headers.at("X-Feeder-Timestamp")), g.body));
    }
    // the API's view: the endpoint (no secret) and its deliveries, the retried one among them
    const json hooks = c->list_webhooks();
    ASSERT_EQ(hooks["items"].size(), 1u);
    EXPECT_EQ(hooks["items"][0]["source"], "config");
    EXPECT_FALSE(hooks["items"][0].contains("secret"));
    EXPECT_EQ(hooks.dump().find("night-shift-secret"), std::string::npos);
    EXPECT_EQ(c->get_farm().dump().find("night-shift-secret"), std::string::npos);
    ASSERT_TRUE(eventually([&] {
        api::ListQuery q;
        q.limit = 50;
        int retries = 0, delivered = 0;
        const json page =
            c->list_webhook_deliveries("night-shift", q);  // held: a range over a temporary's member dangles
        for (const auto& d : page["items"]) {
            retries += d["outcome"] == "retry";
            delivered += d["outcome"] == "delivered";
        }
        return retries == 1 && delivered == 4;
    }));
}

TEST_F(CoreHookTest, EndpointsAreValidatedAndEditedThroughTheApi) {
    auto c = make();
    c->start();
    EXPECT_THROW(
        c->create_webhook({{"id", "x"}, {"url", "https://a.example/h"}, {"secret", "0123456789abcdef"}}, admin),
        api::ApiError);
    try {
        c->create_webhook({{"id", "x"}, {"url", "http://a.example/h"}, {"secret", "short"}}, admin);
        FAIL() << "a short secret was taken";
    } catch (const api::ApiError& e) {
        EXPECT_EQ(e.field(), "/secret");
        EXPECT_NE(e.detail().find("16-256"), std::string::npos) << e.detail();
    }
    const json w = c->create_webhook(
        {{"id", "x"}, {"url", "http://a.example:8080/h"}, {"secret", "0123456789abcdef"}, {"events", {"meal_short"}}},
        admin);
    EXPECT_EQ(w["source"], "api");
    EXPECT_TRUE(w["secret_set"].get<bool>());
    EXPECT_THROW(c->create_webhook({{"id", "x"}, {"url", "http://b/h"}, {"secret", "0123456789abcdef"}}, admin),
                 api::ApiError)
        << "409: exists";
    const json p = c->patch_webhook("x", {{"enabled", false}, {"events", nullptr}}, admin);
    EXPECT_FALSE(p["enabled"].get<bool>());
    EXPECT_EQ(p["events"], json(farm::default_webhook_events()));
    EXPECT_THROW(c->patch_webhook("x", {{"events", {"meal_done"}}}, admin), api::ApiError);
    EXPECT_EQ(c->get_webhook("x")["events"], json(farm::default_webhook_events())) << "a refused patch changed nothing";
    c->patch_webhook("x", {{"enabled", true}}, admin);
    const std::string ping = c->test_webhook("x", admin)["delivery_id"];
    ASSERT_TRUE(eventually([&] { return sent("ping", ""); }));
    c->remove_webhook("x", admin);
    EXPECT_THROW(c->get_webhook("x"), api::ApiError);
    EXPECT_FALSE(ping.empty());
}

// ---- finding 9: a pause that ends by itself ---------------------------------------------------------------

TEST_F(CoreHookTest, APauseUntilATimeEndsByItselfAndSaysSo) {
    auto c = make();
    all_online(*c);
    c->start();
    // farm-local wall-clock time (the dashboard's field), read in the farm's zone (UTC+7)
    json p = c->pause_pond("pond-b", {{"reason", "net repair"}, {"until", "2026-12-14T06:30"}}, op);
    EXPECT_TRUE(p["paused"].get<bool>());
    EXPECT_EQ(p["paused_until"], "2026-12-13T23:30:00.000Z");
    EXPECT_NE(p["paused_reason"].get<std::string>().find("net repair"), std::string::npos);
    EXPECT_THROW(c->pause_pond("pond-a", {{"until", "2026-12-14T05:00"}}, op), api::ApiError) << "in the past";
    EXPECT_THROW(c->pause_pond("pond-a", {{"until", "tomorrow"}}, op), api::ApiError);
    EXPECT_FALSE(c->get_pond("pond-a")["paused"].get<bool>()) << "a refused pause changed nothing";

    clock.set_ms(local("2026-12-14T06:00") + 500);
    c->tick();
    const json meals = c->list_meals(api::ListQuery{});
    for (const auto& m : meals["items"])
        if (m["pond"] == "pond-b") EXPECT_EQ(m["status"], "skipped") << m.dump();
    EXPECT_TRUE(c->get_pond("pond-b")["paused"].get<bool>());

    clock.set_ms(local("2026-12-14T06:30") + 500);
    c->tick();
    p = c->get_pond("pond-b");
    EXPECT_FALSE(p["paused"].get<bool>());
    EXPECT_TRUE(p["paused_until"].is_null());
    bool said = false;
    const json events = c->list_events(api::ListQuery{});
    for (const auto& e : events["items"])
        said = said || (e["kind"] == "pond_resumed" &&
                        e["text"].get<std::string>().find("resumed by the scheduler") != std::string::npos);
    EXPECT_TRUE(said) << events.dump(1);
    bool audited = false;
    const json audit = c->list_audit(api::ListQuery{});
    for (const auto& a : audit["items"])
        audited = audited || (a["user"] == "(scheduler)" && a["path"] == "/api/v1/ponds/pond-b/resume");
    EXPECT_TRUE(audited);
    // an RFC 3339 time with an offset, then a stop-all: nothing resumes by itself after a stop-all
    c->pause_pond("pond-a", {{"until", "2026-12-14T07:00:00+07:00"}}, op);
    c->stop_all({{"reason", "storm"}}, op);
    EXPECT_TRUE(c->get_pond("pond-a")["paused_until"].is_null());
    clock.set_ms(local("2026-12-14T07:10"));
    c->tick();
    EXPECT_TRUE(c->get_pond("pond-a")["paused"].get<bool>());
}

TEST_F(CoreHookTest, TheFarmPausesAndResumesAsAWhole) {
    auto c = make();
    c->start();
    const json r = c->pause_farm({{"reason", "harvest"}, {"until", "2026-12-14T08:00"}}, op);
    EXPECT_EQ(r["paused_ponds"].size(), 2u);
    EXPECT_EQ(r["paused_until"], "2026-12-14T01:00:00.000Z");
    for (const auto& p : c->list_ponds()) EXPECT_EQ(p["paused_until"], "2026-12-14T01:00:00.000Z");
    const json back = c->resume_farm(op);
    EXPECT_EQ(back["resumed_ponds"].size(), 2u);
    for (const auto& p : c->list_ponds()) EXPECT_FALSE(p["paused"].get<bool>());
}

}  // namespace
}  // namespace feeder::service
