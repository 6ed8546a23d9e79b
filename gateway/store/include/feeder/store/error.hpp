// StoreError: the one exception type of the history store, with a code the service maps to HTTP.
#pragma once

#include <stdexcept>
#include <string>

namespace feeder::store {

enum class ErrorCode {
    kInvalid,   // bad argument (caller's fault): 400
    kNotFound,  // no such row: 404
    kConflict,  // a uniqueness or state rule refused the write: 409
    kBusy,      // the database stayed locked past busy_timeout: 503
    kSchema,    // the file is from a newer build, or not a feeder store at all
    kCorrupt,   // not a database / malformed
    kIo,        // disk full, I/O error, cannot open
    kSql,       // anything else SQLite reported (a bug if it happens)
};

const char* to_string(ErrorCode c);

// Every failure of the store throws this; what() says what failed, e.g.
// "doses: request_id 'abc' already used by dose 17". A write that throws changed nothing.
class StoreError : public std::runtime_error {
public:
    StoreError(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
    ErrorCode code() const { return code_; }

private:
    ErrorCode code_;
};

}  // namespace feeder::store
