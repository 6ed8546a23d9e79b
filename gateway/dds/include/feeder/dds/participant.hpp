// RAII domain participant: the root of every DDS entity the gateway creates.
#pragma once

#include <dds/dds.h>

namespace feeder::dds {

// Joins a DDS domain. Cyclone reads its XML configuration (CYCLONEDDS_URI) when the first
// participant of a domain is created in the process, so set the environment before that.
// Deleting the participant deletes every entity below it (topics, writers, readers, waitsets);
// Writer, Reader and TakeLoop must therefore not outlive the Participant they were made from.
class Participant {
public:
    explicit Participant(dds_domainid_t domain = DDS_DOMAIN_DEFAULT);
    ~Participant();
    Participant(const Participant&) = delete;
    Participant& operator=(const Participant&) = delete;
    Participant(Participant&& o) noexcept;
    Participant& operator=(Participant&& o) noexcept;

    dds_entity_t handle() const noexcept { return handle_; }
    dds_domainid_t domain() const noexcept { return domain_; }

private:
    dds_entity_t handle_ = 0;
    dds_domainid_t domain_ = 0;
};

}  // namespace feeder::dds
