// The bridge's side of the register tunnel: which RegisterRequests may reach a unit, and running one on the line.
#pragma once
#include <chrono>
#include <string>

#include "feeder/bus/messages.hpp"
#include "feeder/bus/rtu_line.hpp"

namespace feeder::bus {

// Empty when r may be sent to a unit: the whole range [address, address + count) inside the used
// registers of ONE block flagged remote in the schema, a function that block's table and access
// allow (input: 4; holding R: 3; W: 6 / 16; RW: all three; atomic blocks: 16 of the whole block),
// and a count within the schema's limits (1 for function 6). Otherwise why not, in words for an
// operator (at most 95 characters: RegisterReply::reason is a string<96>).
std::string check_register_request(const RegisterRequest& r);

// The reply timeout of an update's begin, blocks and commit (the unit erases and programs a page,
// up to ~76 ms on the F103, before it answers): the line's own when that is longer.
inline constexpr std::chrono::milliseconds kUpdateWriteTimeout{300};

// Runs a request that passed check_register_request on the line, with the line's retries (a
// tunnelled write is a register write: repeating one after a lost answer writes the same values;
// the command keys it can carry, e.g. a commit of the same CRC, do no harm twice). Line thread
// only. ok with the words read; exception with the unit's code; timeout when no valid answer came.
RegisterReply run_register_request(RtuLine& line, const RegisterRequest& r);

// Line time of one tunnelled transaction at `baud` (both frames, t3.5 gaps, turnaround), without
// retries: what the tunnel's share of the line is measured in.
std::chrono::microseconds register_request_time(const RegisterRequest& r, int baud);

}  // namespace feeder::bus
