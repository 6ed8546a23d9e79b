// Local files of feederctl: the bearer-token file (permissions checked) and atomic output files.
#pragma once

#include <string>

namespace feeder::ctl {

// The token in PATH, surrounding whitespace removed. Throws UsageError when the file cannot be
// read, is not a regular file, is empty, holds control characters (it goes into a header), or
// is accessible by group or others: a bearer token is a password ("chmod 600 PATH").
std::string read_token_file(const std::string& path);

// Writes data to path so that a reader sees the old file or the whole new one, never a part:
// a temporary file in the same folder, fsync, rename over path. The mode is 0666 minus the umask,
// as for a file made by the shell. Throws std::runtime_error naming the path and the OS error;
// the temporary file is removed then and path is untouched.
void write_file_atomically(const std::string& path, const std::string& data);

}  // namespace feeder::ctl
