// Domain participant lifetime.
#include "feeder/dds/participant.hpp"

#include "feeder/dds/error.hpp"

#include <utility>

namespace feeder::dds {

Participant::Participant(dds_domainid_t domain)
    : handle_(check(dds_create_participant(domain, nullptr, nullptr), "dds_create_participant")) {
    // DDS_DOMAIN_DEFAULT resolves to the configured id; remember the one actually joined
    dds_domainid_t id = 0;
    if (dds_get_domainid(handle_, &id) == DDS_RETCODE_OK) domain_ = id;
}

Participant::~Participant() {
    if (handle_ > 0) dds_delete(handle_);  // a destructor cannot throw; nothing to do on failure
}

Participant::Participant(Participant&& o) noexcept : handle_(std::exchange(o.handle_, 0)), domain_(o.domain_) {}

Participant& Participant::operator=(Participant&& o) noexcept {
    if (this != &o) {
        if (handle_ > 0) dds_delete(handle_);
        handle_ = std::exchange(o.handle_, 0);
        domain_ = o.domain_;
    }
    return *this;
}

}  // namespace feeder::dds
