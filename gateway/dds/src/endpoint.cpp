// Topic, writer and reader creation and the status queries behind Writer<T> and Reader<T>.
#include "feeder/dds/endpoint.hpp"

namespace feeder::dds::detail {

dds_entity_t create_topic(dds_entity_t participant, const dds_topic_descriptor_t& desc, const char* name,
                          const TopicQos& qos) {
    const Qos q(qos);
    return check(dds_create_topic(participant, &desc, name, q.get(), nullptr), "dds_create_topic");
}

// The QoS is given to the writer and reader explicitly rather than inherited from the topic, so
// what an endpoint uses is visible here and does not depend on Cyclone's merge rules.
dds_entity_t create_writer(dds_entity_t participant, dds_entity_t topic, const TopicQos& qos) {
    const Qos q(qos);
    return check(dds_create_writer(participant, topic, q.get(), nullptr), "dds_create_writer");
}

dds_entity_t create_reader(dds_entity_t participant, dds_entity_t topic, const TopicQos& qos) {
    const Qos q(qos);
    return check(dds_create_reader(participant, topic, q.get(), nullptr), "dds_create_reader");
}

void delete_entity(dds_entity_t e) noexcept {
    if (e > 0) dds_delete(e);
}

uint32_t matched_readers(dds_entity_t writer) {
    dds_publication_matched_status_t st{};
    check(dds_get_publication_matched_status(writer, &st), "dds_get_publication_matched_status");
    return st.current_count;
}

uint32_t matched_writers(dds_entity_t reader) {
    dds_subscription_matched_status_t st{};
    check(dds_get_subscription_matched_status(reader, &st), "dds_get_subscription_matched_status");
    return st.current_count;
}

bool wait_for_data(dds_entity_t reader, std::chrono::milliseconds timeout) {
    const dds_entity_t pp = check(dds_get_participant(reader), "dds_get_participant");
    // a waitset of its own per call: cheap next to a DDS round trip, and no state shared between callers
    const Entity ws(check(dds_create_waitset(pp), "dds_create_waitset"));
    const Entity cond(check(dds_create_readcondition(reader, DDS_ANY_STATE), "dds_create_readcondition"));
    check(dds_waitset_attach(ws.get(), cond.get(), 0), "dds_waitset_attach");
    const auto n = check(dds_waitset_wait(ws.get(), nullptr, 0, DDS_MSECS(timeout.count())), "dds_waitset_wait");
    dds_waitset_detach(ws.get(), cond.get());
    return n > 0;
}

}  // namespace feeder::dds::detail
