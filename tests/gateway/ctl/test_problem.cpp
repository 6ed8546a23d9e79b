// Rendering of failed answers and the exit code of each status class.
#include <gtest/gtest.h>

#include "feeder/ctl/problem.hpp"

using namespace feeder::ctl;

TEST(CtlProblem, ExitCodePerStatusClass) {
    EXPECT_EQ(exit_code_for_status(200), 0);
    EXPECT_EQ(exit_code_for_status(201), 0);
    EXPECT_EQ(exit_code_for_status(400), 2);
    EXPECT_EQ(exit_code_for_status(404), 2);
    EXPECT_EQ(exit_code_for_status(429), 2);
    EXPECT_EQ(exit_code_for_status(500), 3);
    EXPECT_EQ(exit_code_for_status(503), 3);
    EXPECT_EQ(exit_code_for_status(301), 3);
}

TEST(CtlProblem, TitleDetailAndEveryFieldError) {
    HttpResult r{400,
                 "application/problem+json; charset=utf-8",
                 R"({"type":"about:blank","title":"Invalid request","status":400,"detail":"2 fields are wrong",
                     "errors":[{"pointer":"/target_g","detail":"must be at most 2000"},
                               {"pointer":"/dispenser","detail":"unknown dispenser d9"}]})",
                 {}};
    EXPECT_EQ(render_problem(r),
              "feederctl: Invalid request: 2 fields are wrong\n"
              "  /target_g: must be at most 2000\n"
              "  /dispenser: unknown dispenser d9\n");
}

TEST(CtlProblem, ProblemWithoutDetailOrTitle) {
    EXPECT_EQ(render_problem({409, "application/problem+json", R"({"title":"Conflict"})", {}}),
              "feederctl: Conflict\n");
    EXPECT_EQ(render_problem({404, "application/problem+json", R"({"detail":"no pond p9"})", {}}),
              "feederctl: HTTP 404 Not Found: no pond p9\n");
}

TEST(CtlProblem, ProblemSentAsPlainJsonIsStillReadAsOne) {
    EXPECT_EQ(render_problem({403, "application/json", R"({"title":"Forbidden","detail":"viewer may not dose"})", {}}),
              "feederctl: Forbidden: viewer may not dose\n");
}

TEST(CtlProblem, NonProblemBodies) {
    EXPECT_EQ(render_problem({502, "text/plain", "upstream down\nmore", {}}),
              "feederctl: HTTP 502 Bad Gateway: upstream down\n");
    EXPECT_EQ(render_problem({502, "text/html", "<html><body>Bad</body></html>", {}}),
              "feederctl: HTTP 502 Bad Gateway\n");
    EXPECT_EQ(render_problem({500, "", "", {}}), "feederctl: HTTP 500 Internal Server Error\n");
    EXPECT_EQ(render_problem({500, "application/problem+json", "{not json", {}}),
              "feederctl: HTTP 500 Internal Server Error: {not json\n");
}

TEST(CtlProblem, RedirectNamesTheLocationAndIsNotFollowed) {
    const std::string s = render_problem({301, "text/html", "", {{"Location", "https://gw.farm/api/v1/doses"}}});
    EXPECT_NE(s.find("HTTP 301 Moved Permanently"), std::string::npos) << s;
    EXPECT_NE(s.find("https://gw.farm/api/v1/doses"), std::string::npos) << s;
    EXPECT_NE(s.find("--url"), std::string::npos) << s;
}

TEST(CtlProblem, ServerTextCannotDriveTheTerminal) {
    const std::string s =
        render_problem({400, "application/problem+json", "{\"title\":\"Bad\\u001b[31m\",\"detail\":\"x\\ny\"}", {}});
    EXPECT_EQ(s, "feederctl: Bad?[31m: x y\n");
}

TEST(CtlProblem, ParameterErrorsAndRetryAfter) {
    HttpResult r{
        400,
        "application/problem+json",
        R"({"title":"Invalid request","detail":"bad query","errors":[{"parameter":"date","detail":"must be YYYY-MM-DD"}]})",
        {}};
    EXPECT_EQ(render_problem(r), "feederctl: Invalid request: bad query\n  parameter date: must be YYYY-MM-DD\n");
    HttpResult limited{429,
                       "application/problem+json",
                       R"({"title":"Too many requests","detail":"slow down"})",
                       {{"Retry-After", "3"}}};
    EXPECT_EQ(render_problem(limited), "feederctl: Too many requests: slow down\n  retry after 3 s\n");
}

TEST(CtlProblem, AFieldlessErrorRepeatingTheDetailIsNotPrintedTwice) {
    // what the API sends for a core error without a field: errors [{pointer: "", detail}]
    HttpResult r{409,
                 "application/problem+json",
                 R"({"title":"Conflict","detail":"d1 is dosing","errors":[{"pointer":"","detail":"d1 is dosing"}]})",
                 {}};
    EXPECT_EQ(render_problem(r), "feederctl: Conflict: d1 is dosing\n");
}
