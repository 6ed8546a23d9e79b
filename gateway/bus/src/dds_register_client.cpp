// DdsRegisterClient: RegisterRequest written, the RegisterReply of the same (bus, unit, request_id) waited for.
#include "feeder/bus/dds_register_client.hpp"

#include <algorithm>
#include <exception>

#include "feeder/dds/strings.hpp"
#include "feeder/dds/topic_map.hpp"

namespace feeder::bus {

namespace {
// Ids start from the wall clock (ms, 32 bits), not from 1: a gateway restarted within a request's
// lifetime does not reuse the ids of the requests its previous run may still get replies to.
uint32_t first_id() {
    using namespace std::chrono;
    const auto ms = duration_cast<milliseconds>(system_clock::now().time_since_epoch()).count();
    const auto id = static_cast<uint32_t>(ms);
    return id == 0 ? 1 : id;
}
}  // namespace

DdsRegisterClient::DdsRegisterClient(const dds::Participant& pp) : writer_(pp), reader_(pp), next_id_(first_id()) {
    loop_ = std::make_unique<dds::TakeLoop<feeder_RegisterReply>>(
        reader_, [this](const dds::Sample<feeder_RegisterReply>& s) { on_reply(s); });
}

DdsRegisterClient::~DdsRegisterClient() {
    if (loop_) loop_->stop();
}

bool DdsRegisterClient::wait_for_bridges(uint32_t n, std::chrono::milliseconds timeout) const {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    if (!writer_.wait_for_readers(n, timeout)) return false;
    const auto left =
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    return reader_.wait_for_writers(n, std::max(left, std::chrono::milliseconds(0)));
}

std::timed_mutex& DdsRegisterClient::unit_lock(const std::string& bus, int unit) {
    std::lock_guard<std::mutex> g(mu_);
    auto& m = units_[{bus, unit}];
    if (!m) m = std::make_unique<std::timed_mutex>();
    return *m;
}

RegisterReply DdsRegisterClient::call(const RegisterRequest& req, std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    RegisterRequest r = req;
    if (r.request_id == 0) {
        r.request_id = next_id_++;
        if (r.request_id == 0) r.request_id = next_id_++;  // wrapped: 0 means "pick one"
    }
    // one request per unit in flight: the next waits for this one's reply (or its timeout)
    std::timed_mutex& unit = unit_lock(r.bus, r.unit);
    std::unique_lock<std::timed_mutex> serial(unit, std::defer_lock);
    if (!serial.try_lock_until(deadline))
        return make_register_reply(r, register_status::kTimeout, "another request to this unit was still waiting");
    if (writer_.matched_readers() == 0)
        return make_register_reply(r, register_status::kOffline, "no bridge is subscribed to RegisterRequest");
    const Key key{r.bus, r.unit, r.request_id};
    {
        std::lock_guard<std::mutex> g(mu_);
        waiting_[key] = Slot{};
    }
    try {
        writer_.write(dds::to_dds(r));
    } catch (const std::exception& e) {
        std::lock_guard<std::mutex> g(mu_);
        waiting_.erase(key);
        return make_register_reply(r, register_status::kTimeout, std::string("DDS write failed: ") + e.what());
    }
    std::unique_lock<std::mutex> g(mu_);
    cv_.wait_until(g, deadline, [&] { return waiting_[key].done; });
    Slot slot = std::move(waiting_[key]);
    waiting_.erase(key);
    if (slot.done) return slot.reply;
    return make_register_reply(r, register_status::kTimeout,
                               "no reply from the bridge within " + std::to_string(timeout.count()) + " ms");
}

// TakeLoop thread: hand the reply to its caller, if it is still waiting.
void DdsRegisterClient::on_reply(const dds::Sample<feeder_RegisterReply>& s) {
    if (!s.valid()) return;
    RegisterReply m = dds::from_dds(s.value);
    {
        std::lock_guard<std::mutex> g(mu_);
        auto it = waiting_.find(Key{m.bus, m.unit, m.request_id});
        if (it == waiting_.end() || it->second.done) {
            ++dropped_;  // late (the caller timed out) or another gateway's
            return;
        }
        it->second.done = true;
        it->second.reply = std::move(m);
    }
    cv_.notify_all();
}

}  // namespace feeder::bus
