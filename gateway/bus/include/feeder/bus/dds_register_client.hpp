// DdsRegisterClient: the RegisterPort over DDS, RegisterRequest out to the bridges and RegisterReply matched back.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <tuple>
#include <utility>

#include "feeder/bus/register_port.hpp"
#include "feeder/dds/dds.hpp"

namespace feeder::bus {

// call() writes the request and waits for the reply with the same (bus, unit, request_id); a
// reply nobody waits for (any more) is dropped. Calls to one unit are serialized, so at most one
// request per (bus, unit) instance is in flight, as the topics' keep-last depth assumes; calls to
// different units run side by side. Thread-safe. Made from a participant it must not outlive.
class DdsRegisterClient final : public RegisterPort {
public:
    explicit DdsRegisterClient(const dds::Participant& pp);
    ~DdsRegisterClient() override;
    DdsRegisterClient(const DdsRegisterClient&) = delete;
    DdsRegisterClient& operator=(const DdsRegisterClient&) = delete;

    // Status offline (no request written) when no bridge reads RegisterRequest: volatile, the
    // request would be lost. Status timeout when no reply came in time (the request may still
    // have run: a write then is to be read back, not assumed undone).
    RegisterReply call(const RegisterRequest& r, std::chrono::milliseconds timeout) override;

    // Waits until n bridges read RegisterRequest and their reply writers match ours (start-up).
    bool wait_for_bridges(uint32_t n, std::chrono::milliseconds timeout) const;
    uint64_t replies_dropped() const noexcept { return dropped_; }

private:
    using Key = std::tuple<std::string, int, uint32_t>;  // bus, unit, request_id
    struct Slot {
        bool done = false;
        RegisterReply reply;
    };
    void on_reply(const dds::Sample<feeder_RegisterReply>& s);
    std::timed_mutex& unit_lock(const std::string& bus, int unit);

    dds::Writer<feeder_RegisterRequest> writer_;
    dds::Reader<feeder_RegisterReply> reader_;
    std::atomic<uint32_t> next_id_;
    std::atomic<uint64_t> dropped_{0};
    std::mutex mu_;
    std::condition_variable cv_;
    std::map<Key, Slot> waiting_;                                                     // under mu_
    std::map<std::pair<std::string, int>, std::unique_ptr<std::timed_mutex>> units_;  // under mu_
    std::unique_ptr<dds::TakeLoop<feeder_RegisterReply>> loop_;                       // last: uses the rest
};

}  // namespace feeder::bus
