// Bounded IDL strings (char arrays in the generated C types) to and from std::string.
#pragma once

#include <cstddef>
#include <cstring>
#include <string>

namespace feeder::dds {

// Copies src, truncated to fit with its terminator (bus names are at most 31 characters in the IDL).
template <std::size_t N>
void put(char (&dst)[N], const std::string& src) {
    const std::size_t n = src.size() < N - 1 ? src.size() : N - 1;
    std::memcpy(dst, src.data(), n);
    dst[n] = '\0';
}

// Reads up to the terminator, never past the array.
template <std::size_t N>
std::string get(const char (&src)[N]) {
    return std::string(src, strnlen(src, N));
}

}  // namespace feeder::dds
