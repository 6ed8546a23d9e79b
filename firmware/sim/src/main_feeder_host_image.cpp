// feeder-host-image: writes an application image for the SITL units' slot (a valid header, any body).
// The host cannot execute an ARM image, so a SITL unit runs the host firmware and reports the
// installed header's version in identify; this tool makes the images its updates carry (the
// chip's come from scripts/fw_image.py over the linked feeder-fw-app.bin).
#include <cstdio>
#include <fstream>
#include <iostream>
#include <string>

#include <CLI/CLI.hpp>

#include "feeder/board/host_board.hpp"

int main(int argc, char** argv) {
    CLI::App app{"feeder-host-image: an application image for feeder-sitl units (header as fw_image.py writes it)"};
    std::string out, version = "0.3.0";
    uint32_t body_bytes = 4096, seed = 7, schema_hash = 0;
    app.add_option("--out", out, "file to write")->required();
    app.add_option("--version", version, "MAJOR.MINOR.PATCH the header carries");
    app.add_option("--body-bytes", body_bytes, "bytes after the 256 B header");
    app.add_option("--seed", seed, "seed of the body's pseudo-random bytes");
    app.add_option("--schema-hash", schema_hash, "schema hash the header states (0: the generated one)");
    CLI11_PARSE(app, argc, argv);
    unsigned ma = 0, mi = 0, pa = 0;
    char tail = 0;
    if (std::sscanf(version.c_str(), "%u.%u.%u%c", &ma, &mi, &pa, &tail) != 3 || ma > 255 || mi > 255 || pa > 255) {
        std::cerr << "feeder-host-image: --version must be MAJOR.MINOR.PATCH, each 0..255 (got \"" << version
                  << "\")\n";
        return 2;
    }
    std::vector<uint8_t> img;
    try {
        img = feeder::board::make_host_image(
            {static_cast<uint8_t>(ma), static_cast<uint8_t>(mi), static_cast<uint8_t>(pa), 0}, body_bytes, seed,
            schema_hash);
    } catch (const std::invalid_argument& e) {
        std::cerr << "feeder-host-image: " << e.what() << "\n";
        return 2;
    }
    std::ofstream f(out, std::ios::binary | std::ios::trunc);
    f.write(reinterpret_cast<const char*>(img.data()), static_cast<std::streamsize>(img.size()));
    if (!f) {
        std::cerr << "feeder-host-image: cannot write " << out << "\n";
        return 1;
    }
    std::cout << img.size() << " B, version " << version << "\n";
    return 0;
}
