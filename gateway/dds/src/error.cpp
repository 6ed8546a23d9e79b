// The exception type of the DDS wrapper.
#include "feeder/dds/error.hpp"

namespace feeder::dds {

Error::Error(const char* call, dds_return_t code)
    : std::runtime_error(std::string(call) + ": " + dds_strretcode(code) + " (" + std::to_string(code) + ")"),
      code_(code) {}

}  // namespace feeder::dds
