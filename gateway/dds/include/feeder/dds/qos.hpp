// QoS of a topic as plain data, and the RAII dds_qos_t made from it.
#pragma once

#include <dds/dds.h>

namespace feeder::dds {

// Everything the feeder topics vary. Writers, readers and the topic all get the same QoS, so a
// reader can never request more than a writer offers (which would silently not match).
struct TopicQos {
    dds_reliability_kind_t reliability = DDS_RELIABILITY_RELIABLE;
    dds_durability_kind_t durability = DDS_DURABILITY_VOLATILE;
    dds_history_kind_t history = DDS_HISTORY_KEEP_LAST;
    int32_t depth = 1;  // per instance (per key); ignored for KEEP_ALL
    // How long a sample stays deliverable; DDS_INFINITY = forever. Cyclone counts it on local
    // monotonic clocks (from the write in the writer's history, from arrival in a reader's cache),
    // so clock skew between hosts does not matter.
    dds_duration_t lifespan = DDS_INFINITY;
    // How long dds_write may block on a full reliable history before it returns TIMEOUT.
    dds_duration_t max_blocking = DDS_MSECS(100);
};

// Owns a dds_qos_t. For TRANSIENT_LOCAL it also sets the durability-service history to the same
// history: Cyclone keeps for late joiners what durability_service.history says (default keep-last
// 1), not what history says, so keep-last N would otherwise replay only 1 per instance.
class Qos {
public:
    explicit Qos(const TopicQos& spec);
    ~Qos();
    Qos(const Qos&) = delete;
    Qos& operator=(const Qos&) = delete;
    const dds_qos_t* get() const noexcept { return qos_; }

private:
    dds_qos_t* qos_;
};

}  // namespace feeder::dds
