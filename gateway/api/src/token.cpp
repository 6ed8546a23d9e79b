// Bearer-token hashing, generation and comparison on libsodium.
#include "feeder/api/token.hpp"

#include <mutex>
#include <stdexcept>

#include <sodium.h>

namespace feeder::api {
namespace {

void ensure_sodium() {
    // sodium_init is idempotent but not documented as thread-safe on first call: once is enough.
    static std::once_flag once;
    std::call_once(once, [] {
        if (sodium_init() < 0) throw std::runtime_error("libsodium failed to initialise");
    });
}

}  // namespace

std::string hash_token(const std::string& token) {
    ensure_sodium();
    unsigned char digest[crypto_generichash_BYTES];  // 32 bytes
    crypto_generichash(digest, sizeof digest, reinterpret_cast<const unsigned char*>(token.data()), token.size(),
                       nullptr, 0);
    char hex[sizeof digest * 2 + 1];
    sodium_bin2hex(hex, sizeof hex, digest, sizeof digest);
    return std::string(hex, sizeof digest * 2);
}

std::string new_token() {
    ensure_sodium();
    unsigned char raw[32];
    randombytes_buf(raw, sizeof raw);
    constexpr int kVariant = sodium_base64_VARIANT_URLSAFE_NO_PADDING;
    char text[sodium_base64_ENCODED_LEN(sizeof raw, kVariant)];
    sodium_bin2base64(text, sizeof text, raw, sizeof raw, kVariant);
    sodium_memzero(raw, sizeof raw);
    return std::string(text);
}

bool tokens_equal(const std::string& a, const std::string& b) {
    ensure_sodium();
    // The length of a token is not secret (all tokens and hashes have fixed lengths).
    if (a.size() != b.size()) return false;
    if (a.empty()) return true;
    return sodium_memcmp(a.data(), b.data(), a.size()) == 0;
}

}  // namespace feeder::api
