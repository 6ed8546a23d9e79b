// feederctl: the operators' and scripts' command-line client of the gateway's REST API.
#include <iostream>

#include "feeder/ctl/cli.hpp"

int main(int argc, char** argv) {
    feeder::ctl::Io io{std::cout, std::cerr, std::cin, feeder::ctl::system_getenv, feeder::ctl::system_sleep};
    return feeder::ctl::run(argc, argv, io, &feeder::ctl::request);
}
