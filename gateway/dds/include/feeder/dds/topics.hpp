// The feeder topics: name, idlc descriptor and QoS of each, in one place (mirrored in ../../../README.md).
//
// QoS per topic; depth is per instance, i.e. per key value. Every topic carrying a dose has
// dose_id in its key, so "keep-last 1" there still keeps every dose: one instance per dose.
//
//  topic          reliability  durability       history        lifespan  why
//  UnitIdentity   reliable     transient-local  keep-last 1    -         changes only at (re)identify; a
//                                                                        late dashboard needs it at once
//  UnitState      best-effort  volatile         keep-last 1    -         telemetry at the poll rate: the
//                                                                        next poll replaces a lost sample,
//                                                                        a stale one is worth nothing
//  DoseProgress   reliable     volatile         keep-last 1    -         only the newest state of a dose
//                                                                        matters, but its final update must
//                                                                        arrive; DoseResult is the record
//  DoseResult     reliable     transient-local  keep-last 1    -         the record of a dose: a reader
//                                                                        that was restarting gets the results
//                                                                        it missed, as long as the writer runs
//  BusHealth      reliable     transient-local  keep-last 1    -         one small sample per bus; a late
//                                                                        reader sees the latest (stamp_ns
//                                                                        tells its age) instead of waiting
//  DoseCommandMsg reliable     transient-local  keep-last 1    60 s      must not be lost, also not while the
//                                                                        bridge restarts; replay is safe since
//                                                                        a dose id never doses twice, but only
//                                                                        within the firmware journal (16 doses
//                                                                        per unit) and only while the command
//                                                                        is still meant: lifespan bounds both
//  StopAll        reliable     volatile         keep-all       -         must not be lost; must NOT reach a
//                                                                        late joiner: a bridge starting minutes
//                                                                        later would stop doses started since.
//                                                                        Keyless: keep-last 1 would let a stop
//                                                                        for bus B overwrite an untaken stop
//                                                                        for bus A, so keep-all (stops are rare)
//  RegisterRequest reliable    volatile         keep-last 4    -         the register tunnel, one instance per
//  RegisterReply   reliable    volatile         keep-last 4    -         (bus, unit): must not be lost, must NOT
//                                                                        reach a late joiner (a bridge restarted
//                                                                        minutes later would run a stale write,
//                                                                        a commit; a requester restarted has
//                                                                        forgotten its request). The requester
//                                                                        waits for each reply before its next
//                                                                        request to a unit, so one sample per
//                                                                        instance is in flight; 4 leaves room for
//                                                                        a retry after a timeout, and keep-last
//                                                                        never blocks a writer behind a stalled
//                                                                        reader the way keep-all would
//  PlannedDose    reliable     transient-local  keep-last 1    -         the meals handed to the line ahead
//                                                                        (issue 20): a bridge that starts later
//                                                                        must still get them; one instance per
//                                                                        dose, the gateway unregisters it when
//                                                                        the meal is over
//  MealClaim      reliable     transient-local  keep-last 1    -         "the gateway runs this meal": must reach
//                                                                        a bridge restarted since, or it would
//                                                                        feed it too (per-id safe, but late);
//                                                                        one instance per meal, kept (small)
//  FeedingHold    reliable     transient-local  keep-last 1    -         per pond, the newest hold wins; a late
//                                                                        bridge must know of a pause at once
//  GatewayHeartbeat best-effort volatile        keep-last 1    -         presence: a lost beat is replaced by
//                                                                        the next; an old one means nothing
#pragma once

#include "feeder/dds/qos.hpp"

#include "feeder.h"  // generated by idlc from the generated feeder.idl

#include <type_traits>

namespace feeder::dds {

// Specialized for the feeder topics only: Writer<T> and Reader<T> do not compile for anything
// else, and the descriptor is tied to T here, so a sample can never be (de)serialized with the
// ops of another type.
template <typename T>
struct TopicTraits;

// Samples are copied by value out of the reader's buffers (and handed to other threads), so they
// must not own heap memory: bounded strings become char arrays, which the generator guarantees by
// emitting string<N> only. These asserts catch a generator change to unbounded strings/sequences.
static_assert(std::is_array_v<decltype(feeder_UnitState::bus)>, "feeder.idl strings must be bounded");
static_assert(std::is_array_v<decltype(feeder_StopAll::reason)>, "feeder.idl strings must be bounded");

inline constexpr dds_duration_t kDoseCommandLifespan = DDS_SECS(60);
// Samples kept per (bus, unit) instance of the register tunnel's topics (see the table above).
inline constexpr int32_t kRegisterTunnelDepth = 4;

#define FEEDER_DDS_TOPIC(TYPE, QOS)                                                        \
    template <>                                                                            \
    struct TopicTraits<feeder_##TYPE> {                                                    \
        static constexpr const char* name = "feeder_" #TYPE;                               \
        static const dds_topic_descriptor_t& descriptor() { return feeder_##TYPE##_desc; } \
        static constexpr TopicQos qos = QOS;                                               \
    };                                                                                     \
    static_assert(std::is_trivially_copyable_v<feeder_##TYPE>)

FEEDER_DDS_TOPIC(UnitIdentity,
                 (TopicQos{DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_TRANSIENT_LOCAL, DDS_HISTORY_KEEP_LAST, 1}));
FEEDER_DDS_TOPIC(UnitState, (TopicQos{DDS_RELIABILITY_BEST_EFFORT, DDS_DURABILITY_VOLATILE, DDS_HISTORY_KEEP_LAST, 1}));
FEEDER_DDS_TOPIC(DoseProgress, (TopicQos{DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_VOLATILE, DDS_HISTORY_KEEP_LAST, 1}));
FEEDER_DDS_TOPIC(DoseResult,
                 (TopicQos{DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_TRANSIENT_LOCAL, DDS_HISTORY_KEEP_LAST, 1}));
FEEDER_DDS_TOPIC(BusHealth,
                 (TopicQos{DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_TRANSIENT_LOCAL, DDS_HISTORY_KEEP_LAST, 1}));
FEEDER_DDS_TOPIC(DoseCommandMsg, (TopicQos{DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_TRANSIENT_LOCAL,
                                           DDS_HISTORY_KEEP_LAST, 1, kDoseCommandLifespan}));
FEEDER_DDS_TOPIC(StopAll, (TopicQos{DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_VOLATILE, DDS_HISTORY_KEEP_ALL, 1}));
FEEDER_DDS_TOPIC(RegisterRequest, (TopicQos{DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_VOLATILE, DDS_HISTORY_KEEP_LAST,
                                            kRegisterTunnelDepth}));
FEEDER_DDS_TOPIC(RegisterReply, (TopicQos{DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_VOLATILE, DDS_HISTORY_KEEP_LAST,
                                          kRegisterTunnelDepth}));

FEEDER_DDS_TOPIC(PlannedDose,
                 (TopicQos{DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_TRANSIENT_LOCAL, DDS_HISTORY_KEEP_LAST, 1}));
FEEDER_DDS_TOPIC(MealClaim,
                 (TopicQos{DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_TRANSIENT_LOCAL, DDS_HISTORY_KEEP_LAST, 1}));
FEEDER_DDS_TOPIC(FeedingHold,
                 (TopicQos{DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_TRANSIENT_LOCAL, DDS_HISTORY_KEEP_LAST, 1}));
FEEDER_DDS_TOPIC(GatewayHeartbeat,
                 (TopicQos{DDS_RELIABILITY_BEST_EFFORT, DDS_DURABILITY_VOLATILE, DDS_HISTORY_KEEP_LAST, 1}));

#undef FEEDER_DDS_TOPIC

}  // namespace feeder::dds
