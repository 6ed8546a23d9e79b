// dds_qos_t built from a TopicQos.
#include "feeder/dds/qos.hpp"

#include <new>

namespace feeder::dds {

Qos::Qos(const TopicQos& s) : qos_(dds_create_qos()) {
    if (qos_ == nullptr) throw std::bad_alloc();
    dds_qset_reliability(qos_, s.reliability, s.max_blocking);
    dds_qset_durability(qos_, s.durability);
    dds_qset_history(qos_, s.history, s.depth);
    dds_qset_lifespan(qos_, s.lifespan);
    if (s.durability != DDS_DURABILITY_VOLATILE)
        dds_qset_durability_service(qos_, 0, s.history, s.depth, DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED,
                                    DDS_LENGTH_UNLIMITED);
}

Qos::~Qos() { dds_delete_qos(qos_); }

}  // namespace feeder::dds
