// Exit codes of feederctl and the rendering of failed answers (application/problem+json).
#pragma once

#include <string>

#include "feeder/ctl/http_client.hpp"

namespace feeder::ctl {

// Documented in feederctl --help; scripts rely on them.
enum ExitCode : int {
    kExitOk = 0,
    kExitUsage = 1,         // bad arguments, token file, local file errors
    kExitClient = 2,        // the gateway refused the request (4xx)
    kExitServer = 3,        // the gateway failed (5xx), or an answer feederctl cannot read
    kExitConnection = 4,    // no answer: not running, wrong --url, network, timeout
    kExitNotDelivered = 5,  // dose --wait: the dose ended aborted, failed or lost, or not within --wait-timeout
};

// 2xx -> 0, 4xx -> 2, anything else (5xx, a stray redirect or 1xx) -> 3.
int exit_code_for_status(int status);

// Standard reason phrase ("Not Found"), "" for an unknown code.
const char* reason_phrase(int status);

// The lines printed for a non-2xx answer, each ending in '\n':
//   feederctl: <title>: <detail>
//     <errors[i].pointer>: <errors[i].detail>
// A body that is not a problem document gives "feederctl: HTTP 502 Bad Gateway: <first line>";
// a redirect names its Location (feederctl does not follow them: an https redirect means the
// proxy wants TLS, which feederctl does not speak). Server text is sanitised for the terminal.
std::string render_problem(const HttpResult& r);

}  // namespace feeder::ctl
