// A thread that waits on a reader and hands every taken sample to a callback, to be posted onward.
#pragma once

#include "feeder/dds/endpoint.hpp"

#include <atomic>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <utility>

namespace feeder::dds {

namespace detail {
// The waitset machinery, in take_loop.cpp: a waitset with a read condition on the reader
// (any sample state) and a guard condition as the stop signal.
class TakeWaiter {
public:
    explicit TakeWaiter(dds_entity_t reader);
    // Blocks until data or stop(); false once stop() was called.
    bool wait();
    void stop() noexcept;

private:
    Entity ws_;
    Entity cond_;
    Entity wake_;
    std::atomic<bool> stopping_{false};
};
}  // namespace detail

// Calls on_sample for each sample of a Reader<T> (valid or not, see Sample<T>), on a thread of
// its own. Why a waitset thread and not a Cyclone listener: a listener runs on Cyclone's receive
// thread, where slow work stalls all delivery and acknowledgements of the domain, and tearing a
// listener down while it runs needs care of its own.
//
// The callback runs on the TakeLoop's thread, not the caller's. It must be short and must not
// touch the caller's state directly: post the sample onto the owning executor instead, e.g.
//     TakeLoop<feeder_DoseCommandMsg> loop(reader, [&io](const Sample<feeder_DoseCommandMsg>& s) {
//         asio::post(io, [&bridge, s] { bridge.on_command(s); });   // Sample<T> is copyable
//     });
// It must not destroy its own TakeLoop (the destructor joins the thread it runs on). If it
// throws, the loop ends and error() returns the exception; a DDS error ends the loop the same way.
template <typename T>
class TakeLoop {
public:
    using Callback = std::function<void(const Sample<T>&)>;

    TakeLoop(Reader<T>& reader, Callback on_sample, std::size_t batch = 16)
        : reader_(reader), on_sample_(std::move(on_sample)), batch_(batch), waiter_(reader.handle()), thread_([this] {
              run();
          }) {}

    ~TakeLoop() { stop(); }
    TakeLoop(const TakeLoop&) = delete;
    TakeLoop& operator=(const TakeLoop&) = delete;

    // Wakes the thread and joins it; no callback runs after stop() returns. Idempotent.
    void stop() {
        waiter_.stop();
        if (thread_.joinable()) thread_.join();
    }

    // The exception that ended the loop early, or null.
    std::exception_ptr error() const {
        std::lock_guard<std::mutex> lock(mu_);
        return error_;
    }

private:
    void run() {
        try {
            while (waiter_.wait()) {
                // drain: the read condition stays triggered while samples remain
                for (auto batch = reader_.take(batch_); !batch.empty(); batch = reader_.take(batch_))
                    for (const auto& s : batch) on_sample_(s);
            }
        } catch (...) {
            std::lock_guard<std::mutex> lock(mu_);
            error_ = std::current_exception();
        }
    }

    Reader<T>& reader_;
    Callback on_sample_;
    std::size_t batch_;
    detail::TakeWaiter waiter_;
    mutable std::mutex mu_;
    std::exception_ptr error_;
    std::thread thread_;  // last: starts after every member it uses is constructed
};

}  // namespace feeder::dds
