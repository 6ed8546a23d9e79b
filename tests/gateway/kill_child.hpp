// The crash tests' one fork / SIGKILL / drain sequence: a child reports acknowledgements on a pipe and is killed mid-work.
#pragma once

#include <gtest/gtest.h>

#include <limits.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <thread>
#include <type_traits>

namespace feeder::test {

// Forks a child that runs `body(fd)`, writing one `Ack` per acknowledgement to `fd`; the body never returns (it works
// until killed, and _exit()s on an error of its own). The parent gives each Ack to `take` as it comes; once it has
// taken `acks` of them it waits `then`, kills the child with SIGKILL and takes what the pipe still holds (an Ack
// written before the kill was acknowledged, so it counts). An Ack is one write() of under PIPE_BUF bytes, so it
// arrives whole or not at all. Fails if the child wrote nothing or ended on its own instead of being killed.
template <class Ack, class Body, class Take>
::testing::AssertionResult kill_child_after(std::size_t acks, std::chrono::microseconds then, Body&& body,
                                            Take&& take) {
    static_assert(std::is_trivially_copyable_v<Ack> && sizeof(Ack) < PIPE_BUF, "an Ack is one atomic pipe write");
    int fds[2];
    if (pipe(fds) != 0) return ::testing::AssertionFailure() << "pipe: " << std::strerror(errno);
    const pid_t pid = fork();
    if (pid < 0) {
        close(fds[0]);
        close(fds[1]);
        return ::testing::AssertionFailure() << "fork: " << std::strerror(errno);
    }
    if (pid == 0) {
        close(fds[0]);
        body(fds[1]);
        _exit(5);  // a body that returned: the parent sees an exit, not a kill
    }
    close(fds[1]);
    std::size_t taken = 0;
    Ack a{};
    while (taken < acks && read(fds[0], &a, sizeof a) == static_cast<ssize_t>(sizeof a)) {
        take(a);
        ++taken;
    }
    std::this_thread::sleep_for(then);
    const int killed = kill(pid, SIGKILL);
    int status = 0;
    waitpid(pid, &status, 0);
    while (read(fds[0], &a, sizeof a) == static_cast<ssize_t>(sizeof a)) {
        take(a);
        ++taken;
    }
    close(fds[0]);
    if (killed != 0) return ::testing::AssertionFailure() << "kill: " << std::strerror(errno);
    if (!WIFSIGNALED(status))
        return ::testing::AssertionFailure()
               << "child ended on its own, status " << status << ", after " << taken << " acknowledgements";
    if (taken == 0) return ::testing::AssertionFailure() << "child wrote nothing";
    return ::testing::AssertionSuccess();
}

}  // namespace feeder::test
