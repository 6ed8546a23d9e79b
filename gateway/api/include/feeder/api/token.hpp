// Bearer-token helpers on libsodium: the core stores only hashes and the API never compares in variable time.
#pragma once

#include <string>

namespace feeder::api {

// Lowercase hex of BLAKE2b-256 (crypto_generichash, no key) of the token.
std::string hash_token(const std::string& token);
// 32 random bytes as unpadded base64url (43 characters).
std::string new_token();
// Constant-time equality (sodium_memcmp); strings of different length are unequal.
bool tokens_equal(const std::string& a, const std::string& b);

}  // namespace feeder::api
