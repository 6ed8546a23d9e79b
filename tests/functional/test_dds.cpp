// DDS publish/subscribe on loopback between two processes, and the durability each topic promises.
#include "feeder/dds/dds.hpp"

#include <gtest/gtest.h>

#include <poll.h>
#include <signal.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#ifndef FEEDER_DDS_LOOPBACK_XML
#error "FEEDER_DDS_LOOPBACK_XML must name tests/data/cyclonedds-loopback.xml"
#endif

namespace {

using namespace std::chrono_literals;
using feeder::dds::Participant;
using feeder::dds::Reader;
using feeder::dds::Sample;
using feeder::dds::Writer;

constexpr auto kWait = 10s;  // every wait of the test is bounded by this

// Cyclone reads CYCLONEDDS_URI when a process creates its first participant of a domain.
void use_loopback_config() { setenv("CYCLONEDDS_URI", "file://" FEEDER_DDS_LOOPBACK_XML, 1); }

// A domain of this run only (1..200 of Cyclone's 0..232, ports 7400 + 250 * id), so concurrent
// test runs rarely share one; the bus name (a key) makes a shared domain harmless as well,
// because every wait below accepts only samples of its own bus.
dds_domainid_t run_domain() { return 1 + static_cast<dds_domainid_t>((getpid() * 7919u + time(nullptr)) % 200); }

std::string run_bus() { return "test-" + std::to_string(getpid()); }

template <std::size_t N>
void set_str(char (&dst)[N], const std::string& s) {
    std::snprintf(dst, N, "%s", s.c_str());
}

// Both processes build the expected samples with these, so the parent can compare every field.
feeder_DoseCommandMsg make_command(const std::string& bus) {
    feeder_DoseCommandMsg m{};
    set_str(m.bus, bus);
    m.unit_id = 7;
    m.dose_id = 0xC0FFEE01u;
    m.target_mg = 123456;
    m.controller = 1;
    m.flags = 1;
    return m;
}

feeder_UnitState make_state(const std::string& bus) {
    feeder_UnitState s{};
    set_str(s.bus, bus);
    s.unit_id = 7;
    s.stamp_ns = 1717171717123456789ull;
    s.online = true;
    s.mode = 2;
    s.dose_state = 3;
    s.fault_bits = 0x1002;
    s.last_fault = 9;
    s.mass_raw_mg = -1234;
    s.mass_filtered_mg = 98765;
    s.mass_sigma_mg = 40;
    s.flow_mg_s = 2500;
    s.hopper_mg = -1;
    s.duty = 42.5f;
    s.pitch = -0.0125f;
    s.roll = 0.03125f;
    s.dose_id = 0xC0FFEE01u;
    s.doses_finished = 321;
    s.uptime_s = 86400;
    s.time_s = 1717171717;
    return s;
}

feeder_DoseResult make_result(const std::string& bus) {
    feeder_DoseResult r{};
    set_str(r.bus, bus);
    r.unit_id = 7;
    r.dose_id = 0xC0FFEE01u;
    r.journal_sequence = 17;
    r.target_mg = 123456;
    r.delivered_mg = 123001;
    r.status = 2;
    r.fault = 0;
    r.controller = 1;
    r.cycles = 3;
    r.start_s = 1717171000;
    r.duration_ds = 917;
    return r;
}

// The first valid sample of this run's bus, within the deadline.
template <typename T>
std::optional<T> wait_for_bus(Reader<T>& reader, const std::string& bus, std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    for (;;) {
        for (const Sample<T>& s : reader.take())
            if (s.valid() && bus == s.value.bus) return s.value;
        const auto left =
            std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
        if (left <= 0ms) return std::nullopt;
        reader.wait_for_data(left);
    }
}

// One byte from the other process, or 0 on timeout / closed pipe.
char read_byte(int fd, std::chrono::milliseconds timeout) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, static_cast<int>(timeout.count())) <= 0) return 0;
    char c = 0;
    return read(fd, &c, 1) == 1 ? c : 0;
}

bool write_byte(int fd, char c) { return write(fd, &c, 1) == 1; }

bool result_equal(const feeder_DoseResult& a, const feeder_DoseResult& b) {
    return std::strcmp(a.bus, b.bus) == 0 && a.unit_id == b.unit_id && a.dose_id == b.dose_id &&
           a.journal_sequence == b.journal_sequence && a.target_mg == b.target_mg && a.delivered_mg == b.delivered_mg &&
           a.status == b.status && a.fault == b.fault && a.controller == b.controller && a.cycles == b.cycles &&
           a.start_s == b.start_s && a.duration_ds == b.duration_ds;
}

// Exit codes of the child, so the parent's failure message says which step failed.
enum ChildExit : int {
    kChildOk = 0,
    kNoStateReader = 11,  // the parent's UnitState reader never matched
    kNoAck = 12,          // the parent never said it had both samples
    kNoGo = 13,           // the parent never said the DoseResult was written
    kNoResult = 14,       // the late-joining reader got no DoseResult
    kWrongResult = 15,    // ... or one with other field values
    kException = 16,
};

const char* child_exit_text(int code) {
    switch (code) {
        case kChildOk: return "ok";
        case kNoStateReader: return "UnitState reader never matched";
        case kNoAck: return "no ack from the parent";
        case kNoGo: return "no go from the parent";
        case kNoResult: return "late joiner got no DoseResult";
        case kWrongResult: return "late joiner got a different DoseResult";
        case kException: return "DDS exception in the child";
        default: return "unexpected exit code";
    }
}

// The child: publishes a command and telemetry, then comes back as a late joiner for the result.
int child_main(dds_domainid_t domain, const std::string& bus, int from_parent) {
    try {
        {
            Participant pp(domain);
            Writer<feeder_DoseCommandMsg> commands(pp);
            Writer<feeder_UnitState> states(pp);
            // transient-local: the parent's reader gets it even if it is created after this write
            commands.write(make_command(bus));
            // best-effort volatile: only a matched reader can get it, and any single sample may be
            // lost, so publish at a poll-like rate until the parent has one
            if (!states.wait_for_readers(1, kWait)) return kNoStateReader;
            const auto deadline = std::chrono::steady_clock::now() + kWait;
            for (;;) {
                states.write(make_state(bus));
                if (read_byte(from_parent, 50ms) == 'A') break;
                if (std::chrono::steady_clock::now() > deadline) return kNoAck;
            }
        }  // participant deleted: what follows joins the domain afresh
        if (read_byte(from_parent, kWait) != 'B') return kNoGo;
        Participant pp(domain);
        Reader<feeder_DoseResult> results(pp);
        const auto got = wait_for_bus(results, bus, kWait);
        if (!got) return kNoResult;
        return result_equal(*got, make_result(bus)) ? kChildOk : kWrongResult;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "test_dds child: %s\n", e.what());
        return kException;
    }
}

// Kills and reaps the child if the parent leaves early (a failed ASSERT), so no process outlives the test.
struct ChildGuard {
    pid_t pid;
    bool reaped = false;
    ~ChildGuard() {
        if (!reaped) {
            kill(pid, SIGKILL);
            waitpid(pid, nullptr, 0);
        }
    }
    // The child's exit code, or -1 if it did not exit in time (then it is killed) or was killed.
    int wait_exit(std::chrono::milliseconds timeout) {
        const auto deadline = std::chrono::steady_clock::now() + timeout;
        int status = 0;
        for (;;) {
            const pid_t r = waitpid(pid, &status, WNOHANG);
            if (r == pid) break;
            if (r < 0 || std::chrono::steady_clock::now() > deadline) return -1;  // guard kills it
            std::this_thread::sleep_for(20ms);
        }
        reaped = true;
        return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    }
};

}  // namespace

// Child publishes DoseCommandMsg (reliable, transient-local) and UnitState (best-effort); the
// parent receives both with keys and fields intact, then publishes a DoseResult that the child
// reads with a new participant created after the write: a late joiner, served by transient-local.
TEST(DdsLoopback, TwoProcessesPublishSubscribeAndLateJoiner) {
    use_loopback_config();
    const dds_domainid_t domain = run_domain();
    const std::string bus = run_bus();
    SCOPED_TRACE("domain " + std::to_string(domain) + ", bus " + bus);

    int to_child[2];
    ASSERT_EQ(pipe(to_child), 0);
    // Fork before this process creates any DDS entity: Cyclone starts threads, and a child forked
    // from a multi-threaded process may inherit locks held by threads that do not exist in it.
    const pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
        close(to_child[1]);
        const int code = child_main(domain, bus, to_child[0]);
        std::fflush(stderr);
        _exit(code);  // not exit(): the child must not run the parent's gtest teardown or atexit handlers
    }
    close(to_child[0]);
    ChildGuard child{pid};

    {
        Participant pp(domain);
        Reader<feeder_DoseCommandMsg> commands(pp);
        Reader<feeder_UnitState> states(pp);

        const auto cmd = wait_for_bus(commands, bus, kWait);
        ASSERT_TRUE(cmd.has_value()) << "no DoseCommandMsg from the child";
        const feeder_DoseCommandMsg want_cmd = make_command(bus);
        EXPECT_STREQ(cmd->bus, want_cmd.bus);
        EXPECT_EQ(cmd->unit_id, want_cmd.unit_id);
        EXPECT_EQ(cmd->dose_id, want_cmd.dose_id);
        EXPECT_EQ(cmd->target_mg, want_cmd.target_mg);
        EXPECT_EQ(cmd->controller, want_cmd.controller);
        EXPECT_EQ(cmd->flags, want_cmd.flags);

        const auto st = wait_for_bus(states, bus, kWait);
        ASSERT_TRUE(st.has_value()) << "no UnitState from the child";
        const feeder_UnitState want = make_state(bus);
        EXPECT_STREQ(st->bus, want.bus);
        EXPECT_EQ(st->unit_id, want.unit_id);
        EXPECT_EQ(st->stamp_ns, want.stamp_ns);
        EXPECT_EQ(st->online, want.online);
        EXPECT_EQ(st->mode, want.mode);
        EXPECT_EQ(st->dose_state, want.dose_state);
        EXPECT_EQ(st->fault_bits, want.fault_bits);
        EXPECT_EQ(st->last_fault, want.last_fault);
        EXPECT_EQ(st->mass_raw_mg, want.mass_raw_mg);
        EXPECT_EQ(st->mass_filtered_mg, want.mass_filtered_mg);
        EXPECT_EQ(st->mass_sigma_mg, want.mass_sigma_mg);
        EXPECT_EQ(st->flow_mg_s, want.flow_mg_s);
        EXPECT_EQ(st->hopper_mg, want.hopper_mg);
        EXPECT_EQ(st->duty, want.duty);  // exact: the float travels bit for bit
        EXPECT_EQ(st->pitch, want.pitch);
        EXPECT_EQ(st->roll, want.roll);
        EXPECT_EQ(st->dose_id, want.dose_id);
        EXPECT_EQ(st->doses_finished, want.doses_finished);
        EXPECT_EQ(st->uptime_s, want.uptime_s);
        EXPECT_EQ(st->time_s, want.time_s);
        ASSERT_TRUE(write_byte(to_child[1], 'A'));

        // written before the child's reader exists; the writer must live until the child has read it
        Writer<feeder_DoseResult> results(pp);
        results.write(make_result(bus));
        ASSERT_TRUE(write_byte(to_child[1], 'B'));

        const int code = child.wait_exit(kWait + kWait);
        EXPECT_EQ(code, kChildOk) << "child: " << child_exit_text(code);
    }
    close(to_child[1]);
}

// The durability split within one process: a DoseResult written before its reader existed is
// delivered, a StopAll written before its reader existed is not (a stop minutes old must not
// stop doses started since).
TEST(DdsLoopback, LateJoinerGetsResultsButNotStops) {
    use_loopback_config();
    const std::string bus = run_bus() + "-late";
    Participant pp(run_domain());

    Writer<feeder_DoseResult> results(pp);
    Writer<feeder_StopAll> stops(pp);
    results.write(make_result(bus));
    feeder_StopAll stop{};
    set_str(stop.bus, bus);
    stop.stop_sequence = 1;
    set_str(stop.reason, "test: stop before the reader joined");
    stops.write(stop);

    Reader<feeder_DoseResult> late_results(pp);
    Reader<feeder_StopAll> late_stops(pp);
    const auto got = wait_for_bus(late_results, bus, kWait);
    ASSERT_TRUE(got.has_value()) << "transient-local DoseResult not replayed";
    EXPECT_TRUE(result_equal(*got, make_result(bus)));
    // the result arrived through the same local delivery path, so a replayed stop would be there by now
    EXPECT_FALSE(wait_for_bus(late_stops, bus, 300ms).has_value()) << "StopAll was replayed to a late joiner";

    // and a stop written while the reader exists does arrive
    ASSERT_TRUE(stops.wait_for_readers(1, kWait));
    stop.stop_sequence = 2;
    stops.write(stop);
    const auto live = wait_for_bus(late_stops, bus, kWait);
    ASSERT_TRUE(live.has_value());
    EXPECT_EQ(live->stop_sequence, 2u);
}

// The register tunnel is volatile: a request written before any bridge read it is never run by a
// bridge that starts later (it could be a configuration commit nobody waits for any more); one
// written while the reader exists arrives whole, its fixed-size words included.
TEST(DdsLoopback, RegisterRequestsReachOnlyMatchedBridges) {
    use_loopback_config();
    const std::string bus = run_bus() + "-tunnel";
    Participant pp(run_domain());
    Writer<feeder_RegisterRequest> requests(pp);
    feeder_RegisterRequest r{};
    set_str(r.bus, bus);
    r.unit_id = 3;
    r.request_id = 41;
    r.function = 16;
    r.address = 0x1008;
    r.count = 2;
    r.words[0] = 0xBEEF;
    r.words[1] = 0x5A01;
    requests.write(r);
    Reader<feeder_RegisterRequest> late(pp);
    ASSERT_TRUE(requests.wait_for_readers(1, kWait));
    EXPECT_FALSE(wait_for_bus(late, bus, 300ms).has_value()) << "a RegisterRequest was replayed to a late joiner";
    r.request_id = 42;
    r.words[122] = 0x1234;
    requests.write(r);
    const auto got = wait_for_bus(late, bus, kWait);
    ASSERT_TRUE(got.has_value());
    EXPECT_EQ(got->request_id, 42u);
    EXPECT_EQ(got->words[1], 0x5A01);
    EXPECT_EQ(got->words[122], 0x1234);
}

// TakeLoop calls back on its own thread; the callback posts onto the caller's executor (here a
// minimal queue drained by the test thread), and nothing is called back after stop().
TEST(DdsLoopback, TakeLoopPostsOntoTheCallersExecutor) {
    use_loopback_config();
    const std::string bus = run_bus() + "-loop";
    Participant pp(run_domain());
    Writer<feeder_DoseProgress> writer(pp);
    Reader<feeder_DoseProgress> reader(pp);

    std::mutex mu;
    std::condition_variable cv;
    std::deque<std::function<void()>> executor;  // stands in for the gateway's io_context
    const auto test_thread = std::this_thread::get_id();
    std::thread::id callback_thread;
    std::vector<uint32_t> handled;  // touched on the test thread only, by the posted work

    feeder::dds::TakeLoop<feeder_DoseProgress> loop(reader, [&](const Sample<feeder_DoseProgress>& s) {
        std::lock_guard<std::mutex> lock(mu);
        callback_thread = std::this_thread::get_id();
        executor.push_back([&handled, s] {
            if (s.valid()) handled.push_back(s.value.dose_id);
        });
        cv.notify_one();
    });

    ASSERT_TRUE(writer.wait_for_readers(1, kWait));
    for (uint32_t id = 1; id <= 3; ++id) {  // three doses: three instances, keep-last 1 each keeps all
        feeder_DoseProgress p{};
        set_str(p.bus, bus);
        p.unit_id = 7;
        p.dose_id = id;
        p.delivered_mg = static_cast<int32_t>(id * 1000);
        writer.write(p);
    }
    const auto deadline = std::chrono::steady_clock::now() + kWait;
    while (handled.size() < 3 && std::chrono::steady_clock::now() < deadline) {
        std::function<void()> work;
        {
            std::unique_lock<std::mutex> lock(mu);
            cv.wait_until(lock, deadline, [&] { return !executor.empty(); });
            if (executor.empty()) break;
            work = std::move(executor.front());
            executor.pop_front();
        }
        work();  // runs here, on the "I/O context" thread
    }
    const auto stop_start = std::chrono::steady_clock::now();
    loop.stop();
    // stop() wakes the blocked waitset at once (a guard condition), not at the next re-check
    EXPECT_LT(std::chrono::steady_clock::now() - stop_start, 500ms);
    std::sort(handled.begin(), handled.end());  // three instances: take orders them by instance, not by write
    EXPECT_EQ(handled, (std::vector<uint32_t>{1, 2, 3}));
    EXPECT_NE(callback_thread, test_thread);
    EXPECT_FALSE(loop.error());
}

// What the writers actually run with is the table in topics.hpp, including the history Cyclone
// keeps for late joiners (durability_service), which is not the plain history setting.
template <typename T>
void expect_writer_qos(const Participant& pp) {
    using Traits = feeder::dds::TopicTraits<T>;
    SCOPED_TRACE(Traits::name);
    Writer<T> w(pp);
    dds_qos_t* q = dds_create_qos();
    ASSERT_EQ(dds_get_qos(w.handle(), q), DDS_RETCODE_OK);
    dds_reliability_kind_t rel{};
    dds_duration_t blocking = 0;
    ASSERT_TRUE(dds_qget_reliability(q, &rel, &blocking));
    EXPECT_EQ(rel, Traits::qos.reliability);
    dds_durability_kind_t dur{};
    ASSERT_TRUE(dds_qget_durability(q, &dur));
    EXPECT_EQ(dur, Traits::qos.durability);
    dds_history_kind_t hist{};
    int32_t depth = 0;
    ASSERT_TRUE(dds_qget_history(q, &hist, &depth));
    EXPECT_EQ(hist, Traits::qos.history);
    if (hist == DDS_HISTORY_KEEP_LAST) {
        EXPECT_EQ(depth, Traits::qos.depth);
    }
    dds_duration_t life = 0;
    ASSERT_TRUE(dds_qget_lifespan(q, &life));
    EXPECT_EQ(life, Traits::qos.lifespan);
    if (dur == DDS_DURABILITY_TRANSIENT_LOCAL) {
        dds_duration_t cleanup = 0;
        dds_history_kind_t tl_hist{};
        int32_t tl_depth = 0, a = 0, b = 0, c = 0;
        ASSERT_TRUE(dds_qget_durability_service(q, &cleanup, &tl_hist, &tl_depth, &a, &b, &c));
        EXPECT_EQ(tl_hist, Traits::qos.history);
        if (tl_hist == DDS_HISTORY_KEEP_LAST) {
            EXPECT_EQ(tl_depth, Traits::qos.depth);
        }
    }
    dds_delete_qos(q);
}

TEST(DdsLoopback, WritersRunWithTheDocumentedQos) {
    use_loopback_config();
    Participant pp(run_domain());
    expect_writer_qos<feeder_UnitIdentity>(pp);
    expect_writer_qos<feeder_UnitState>(pp);
    expect_writer_qos<feeder_DoseProgress>(pp);
    expect_writer_qos<feeder_DoseResult>(pp);
    expect_writer_qos<feeder_BusHealth>(pp);
    expect_writer_qos<feeder_DoseCommandMsg>(pp);
    expect_writer_qos<feeder_StopAll>(pp);
    expect_writer_qos<feeder_RegisterRequest>(pp);
    expect_writer_qos<feeder_RegisterReply>(pp);
    EXPECT_EQ(feeder::dds::TopicTraits<feeder_DoseCommandMsg>::qos.lifespan, DDS_SECS(60));
    // the register tunnel as README.md documents it: reliable, volatile, keep-last 4 per (bus, unit)
    for (const auto& q :
         {feeder::dds::TopicTraits<feeder_RegisterRequest>::qos, feeder::dds::TopicTraits<feeder_RegisterReply>::qos}) {
        EXPECT_EQ(q.reliability, DDS_RELIABILITY_RELIABLE);
        EXPECT_EQ(q.durability, DDS_DURABILITY_VOLATILE);
        EXPECT_EQ(q.history, DDS_HISTORY_KEEP_LAST);
        EXPECT_EQ(q.depth, 4);
    }
}

// A negative Cyclone return code becomes an exception carrying dds_strretcode's text.
TEST(DdsLoopback, ErrorsBecomeExceptions) {
    try {
        feeder::dds::check(DDS_RETCODE_BAD_PARAMETER, "dds_something");
        FAIL() << "no exception";
    } catch (const feeder::dds::Error& e) {
        EXPECT_EQ(e.code(), DDS_RETCODE_BAD_PARAMETER);
        EXPECT_NE(std::string(e.what()).find("dds_something"), std::string::npos);
        EXPECT_NE(std::string(e.what()).find(dds_strretcode(DDS_RETCODE_BAD_PARAMETER)), std::string::npos);
    }
    EXPECT_THROW(Participant(DDS_DOMAIN_DEFAULT - 1), feeder::dds::Error);  // no such domain id
}
