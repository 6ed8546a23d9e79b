// Token file with a permission check, and atomic output files (temporary file + rename).
#include "feeder/ctl/files.hpp"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <vector>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include "feeder/ctl/url.hpp"

namespace feeder::ctl {

namespace {

std::string os_error(int err) { return std::strerror(err); }

std::string octal_mode(mode_t m) {
    char buf[8];
    std::snprintf(buf, sizeof buf, "%04o", static_cast<unsigned>(m & 07777));
    return buf;
}

struct Fd {
    int fd = -1;
    ~Fd() {
        if (fd >= 0) ::close(fd);
    }
};

}  // namespace

std::string read_token_file(const std::string& path) {
    Fd f;
    f.fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NOCTTY);
    if (f.fd < 0) throw UsageError("cannot read token file " + path + ": " + os_error(errno));
    // fstat on the open file, not stat on the name: the mode checked is that of the file read.
    struct stat st {};
    if (::fstat(f.fd, &st) != 0) throw UsageError("cannot read token file " + path + ": " + os_error(errno));
    if (!S_ISREG(st.st_mode)) throw UsageError("token file " + path + " is not a regular file");
    if (st.st_mode & 077)
        throw UsageError("token file " + path + " is accessible by group or others (mode " + octal_mode(st.st_mode) +
                         "); a token is a password: chmod 600 " + path);
    std::string token;
    char buf[4096];
    for (;;) {
        const ssize_t n = ::read(f.fd, buf, sizeof buf);
        if (n < 0 && errno == EINTR) continue;
        if (n < 0) throw UsageError("cannot read token file " + path + ": " + os_error(errno));
        if (n == 0) break;
        token.append(buf, static_cast<std::size_t>(n));
        if (token.size() > 64 * 1024) throw UsageError("token file " + path + " is too large to hold a token");
    }
    const auto first = token.find_first_not_of(" \t\r\n");
    if (first == std::string::npos) throw UsageError("token file " + path + " is empty");
    token = token.substr(first, token.find_last_not_of(" \t\r\n") - first + 1);
    for (unsigned char c : token)
        if (c < 0x21 || c == 0x7f)
            throw UsageError("token file " + path +
                             " holds more than one word or control characters; it must hold the token only");
    return token;
}

void write_file_atomically(const std::string& path, const std::string& data) {
    // Same folder as the target: rename is atomic only within one file system.
    std::vector<char> tmp(path.begin(), path.end());
    const std::string suffix = ".tmp.XXXXXX";
    tmp.insert(tmp.end(), suffix.begin(), suffix.end());
    tmp.push_back('\0');
    const int fd = ::mkstemp(tmp.data());
    if (fd < 0) throw std::runtime_error("cannot write " + path + ": " + os_error(errno));
    const std::string tmp_path = tmp.data();
    auto fail = [&](const std::string& what) {
        const int err = errno;
        ::close(fd);
        ::unlink(tmp_path.c_str());
        throw std::runtime_error("cannot write " + path + ": " + what + ": " + os_error(err));
    };

    // mkstemp makes 0600; an export is an ordinary file, readable as the umask allows.
    const mode_t mask = ::umask(0);
    ::umask(mask);
    if (::fchmod(fd, 0666 & ~mask) != 0) fail("chmod");
    std::size_t done = 0;
    while (done < data.size()) {
        const ssize_t n = ::write(fd, data.data() + done, data.size() - done);
        if (n < 0 && errno == EINTR) continue;
        if (n < 0) fail("write");
        done += static_cast<std::size_t>(n);
    }
    if (::fsync(fd) != 0) fail("fsync");
    if (::close(fd) != 0) {
        const int err = errno;
        ::unlink(tmp_path.c_str());
        throw std::runtime_error("cannot write " + path + ": close: " + os_error(err));
    }
    if (::rename(tmp_path.c_str(), path.c_str()) != 0) {
        const int err = errno;
        ::unlink(tmp_path.c_str());
        throw std::runtime_error("cannot write " + path + ": rename: " + os_error(err));
    }
}

}  // namespace feeder::ctl
