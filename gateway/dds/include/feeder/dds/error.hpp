// Cyclone DDS return codes turned into exceptions, so no negative handle is ever used as an entity.
#pragma once

#include <dds/dds.h>

#include <stdexcept>
#include <string>

namespace feeder::dds {

// A failed Cyclone call: what() names the call and carries dds_strretcode's text.
class Error : public std::runtime_error {
public:
    Error(const char* call, dds_return_t code);
    dds_return_t code() const noexcept { return code_; }

private:
    dds_return_t code_;
};

// Cyclone returns entities and counts as non-negative values and errors as negative codes in the
// same int32 (dds_entity_t and dds_return_t are both int32_t): pass every result through here.
inline int32_t check(int32_t rc, const char* call) {
    if (rc < 0) throw Error(call, rc);
    return rc;
}

}  // namespace feeder::dds
