// Typed Writer<T> and Reader<T> over the Cyclone C API, with the topic's QoS from TopicTraits<T>.
#pragma once

#include "feeder/dds/error.hpp"
#include "feeder/dds/participant.hpp"
#include "feeder/dds/qos.hpp"
#include "feeder/dds/topics.hpp"

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace feeder::dds {

namespace detail {
// Non-template halves, in endpoint.cpp. Each endpoint creates its own topic entity: Cyclone
// shares one topic definition per name and participant, and deleting the endpoint's topic entity
// alongside it keeps lifetimes simple.
dds_entity_t create_topic(dds_entity_t participant, const dds_topic_descriptor_t& desc, const char* name,
                          const TopicQos& qos);
dds_entity_t create_writer(dds_entity_t participant, dds_entity_t topic, const TopicQos& qos);
dds_entity_t create_reader(dds_entity_t participant, dds_entity_t topic, const TopicQos& qos);
// Deletes an entity, ignoring the result: it may be gone with its participant already.
void delete_entity(dds_entity_t e) noexcept;
uint32_t matched_readers(dds_entity_t writer);
uint32_t matched_writers(dds_entity_t reader);
// Polls count() every 10 ms until it reaches n or the timeout passes; for start-up and tests.
template <typename Count>
bool wait_count(Count count, uint32_t n, std::chrono::milliseconds timeout);
bool wait_for_data(dds_entity_t reader, std::chrono::milliseconds timeout);
// Move-only owner of one entity handle.
class Entity {
public:
    Entity() = default;
    explicit Entity(dds_entity_t h) noexcept : h_(h) {}
    ~Entity() { delete_entity(h_); }
    Entity(const Entity&) = delete;
    Entity& operator=(const Entity&) = delete;
    Entity(Entity&& o) noexcept : h_(o.h_) { o.h_ = 0; }
    Entity& operator=(Entity&& o) noexcept {
        if (this != &o) {
            delete_entity(h_);
            h_ = o.h_;
            o.h_ = 0;
        }
        return *this;
    }
    dds_entity_t get() const noexcept { return h_; }

private:
    dds_entity_t h_ = 0;
};
}  // namespace detail

// A sample as taken: the data and its DDS metadata. info.valid_data is false for the key-only
// samples that report an instance disposed or without writers; then only the key fields of value
// are meaningful.
template <typename T>
struct Sample {
    T value{};
    dds_sample_info_t info{};
    bool valid() const noexcept { return info.valid_data; }
};

template <typename T>
class Writer {
public:
    explicit Writer(const Participant& p)
        : topic_(detail::create_topic(p.handle(), TopicTraits<T>::descriptor(), TopicTraits<T>::name,
                                      TopicTraits<T>::qos)),
          writer_(detail::create_writer(p.handle(), topic_.get(), TopicTraits<T>::qos)) {}

    // Reliable topics may block up to the QoS max_blocking when the history is full; then TIMEOUT.
    void write(const T& sample) { check(dds_write(writer_.get(), &sample), "dds_write"); }
    // Marks the instance (key of sample) deleted for every reader; also ends its transient-local replay.
    void dispose(const T& key) { check(dds_dispose(writer_.get(), &key), "dds_dispose"); }
    // Stops keeping the instance without declaring it deleted; frees it in the writer's history.
    void unregister(const T& key) { check(dds_unregister_instance(writer_.get(), &key), "dds_unregister_instance"); }

    uint32_t matched_readers() const { return detail::matched_readers(writer_.get()); }
    // Volatile topics (UnitState, StopAll) deliver only to readers already matched.
    bool wait_for_readers(uint32_t n, std::chrono::milliseconds timeout) const {
        return detail::wait_count([this] { return matched_readers(); }, n, timeout);
    }
    dds_entity_t handle() const noexcept { return writer_.get(); }

private:
    detail::Entity topic_;
    detail::Entity writer_;
};

template <typename T>
class Reader {
public:
    explicit Reader(const Participant& p)
        : topic_(detail::create_topic(p.handle(), TopicTraits<T>::descriptor(), TopicTraits<T>::name,
                                      TopicTraits<T>::qos)),
          reader_(detail::create_reader(p.handle(), topic_.get(), TopicTraits<T>::qos)) {}
    // A reader that keeps the last `depth` samples of each instance instead of the topic's own
    // history: for an observer that must see every state a keep-last-1 instance passes through
    // (a test that checks a dose was held before it ran), not only the newest one when it gets to
    // take. History is a local reader setting, so this still matches the topic's writers.
    Reader(const Participant& p, int32_t depth)
        : topic_(detail::create_topic(p.handle(), TopicTraits<T>::descriptor(), TopicTraits<T>::name,
                                      TopicTraits<T>::qos)),
          reader_(detail::create_reader(p.handle(), topic_.get(), with_depth(TopicTraits<T>::qos, depth))) {}

    // Takes (removes) up to max samples, valid or not; empty when there are none. Never blocks.
    std::vector<Sample<T>> take(std::size_t max = 16) {
        if (max == 0) return {};
        // Cyclone deserializes into these buffers; the types own no heap memory (see topics.hpp),
        // so nothing needs dds_sample_free and the values can be copied out freely.
        std::vector<T> data(max);
        std::vector<void*> ptrs(max);
        std::vector<dds_sample_info_t> infos(max);
        for (std::size_t i = 0; i < max; ++i) ptrs[i] = &data[i];
        const auto n = static_cast<std::size_t>(
            check(dds_take(reader_.get(), ptrs.data(), infos.data(), max, static_cast<uint32_t>(max)), "dds_take"));
        std::vector<Sample<T>> out(n);
        for (std::size_t i = 0; i < n; ++i) out[i] = Sample<T>{data[i], infos[i]};
        return out;
    }

    // Blocks until a sample is there (or was already) or the timeout passes; true = data.
    bool wait_for_data(std::chrono::milliseconds timeout) { return detail::wait_for_data(reader_.get(), timeout); }

    uint32_t matched_writers() const { return detail::matched_writers(reader_.get()); }
    bool wait_for_writers(uint32_t n, std::chrono::milliseconds timeout) const {
        return detail::wait_count([this] { return matched_writers(); }, n, timeout);
    }
    dds_entity_t handle() const noexcept { return reader_.get(); }

private:
    static TopicQos with_depth(TopicQos q, int32_t depth) {
        q.history = DDS_HISTORY_KEEP_LAST;
        q.depth = depth;
        return q;
    }
    detail::Entity topic_;
    detail::Entity reader_;
};

template <typename Count>
bool detail::wait_count(Count count, uint32_t n, std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    for (;;) {
        if (count() >= n) return true;
        if (std::chrono::steady_clock::now() >= deadline) return false;
        dds_sleepfor(DDS_MSECS(10));
    }
}

}  // namespace feeder::dds
