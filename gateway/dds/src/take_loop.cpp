// The waitset behind TakeLoop<T>.
#include "feeder/dds/take_loop.hpp"

namespace feeder::dds::detail {

TakeWaiter::TakeWaiter(dds_entity_t reader)
    : ws_(check(dds_create_waitset(check(dds_get_participant(reader), "dds_get_participant")), "dds_create_waitset")),
      cond_(check(dds_create_readcondition(reader, DDS_ANY_STATE), "dds_create_readcondition")),
      wake_(check(dds_create_guardcondition(check(dds_get_participant(reader), "dds_get_participant")),
                  "dds_create_guardcondition")) {
    check(dds_waitset_attach(ws_.get(), cond_.get(), 0), "dds_waitset_attach");
    check(dds_waitset_attach(ws_.get(), wake_.get(), 1), "dds_waitset_attach");
}

bool TakeWaiter::wait() {
    while (!stopping_.load()) {
        // a finite wait only to re-check stopping_ if a trigger were ever missed; the trigger is the real wake-up
        const auto n = check(dds_waitset_wait(ws_.get(), nullptr, 0, DDS_SECS(1)), "dds_waitset_wait");
        if (stopping_.load()) return false;
        if (n > 0) return true;
    }
    return false;
}

void TakeWaiter::stop() noexcept {
    stopping_.store(true);
    // A guard condition, not dds_waitset_set_trigger: in Cyclone 0.10.2 the waitset's own trigger
    // does not wake a dds_waitset_wait already blocked (measured: stop() then took the full 1 s
    // re-check period), while an attached guard condition does.
    dds_set_guardcondition(wake_.get(), true);
}

}  // namespace feeder::dds::detail
