// feeder::hal for the host: the firmware's hardware is a HostBoard the simulation fills and reads.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <stdexcept>

#include "feeder/board/hal.hpp"
#include "feeder/board/host_board.hpp"
#include "feeder/modbus_bank.hpp"
#include "feeder/proto/registers.hpp"

namespace feeder::board {

namespace {
HostBoard* g_board = nullptr;

HostBoard& selected() {
    if (g_board == nullptr) throw std::logic_error("feeder::hal called with no HostBoard selected");
    return *g_board;
}
}  // namespace

void select_board(HostBoard* b) { g_board = b; }

ProgramFlash::ProgramFlash() : mem_(kBytes, 0xFF) {}
ProgramFlash::~ProgramFlash() {
    if (fd_ >= 0) close(fd_);
}

bool ProgramFlash::erase_page(uint16_t page) {
    if (page >= boot::kDevicePages) return false;
    std::memset(mem_.data() + page * kPageBytes, 0xFF, kPageBytes);
    ++erases_;
    write_through(page * kPageBytes, kPageBytes);
    return true;
}

bool ProgramFlash::program_halfword(uint32_t addr, uint16_t value) {
    if (addr % 2 != 0 || addr + 2 > kBytes) return false;
    const uint16_t old = static_cast<uint16_t>(mem_[addr] | (mem_[addr + 1] << 8));
    if (old != 0xFFFF && value != 0) return false;  // the F103's rule: an erased half-word, or 0x0000
    mem_[addr] = static_cast<uint8_t>(value & 0xFF);
    mem_[addr + 1] = static_cast<uint8_t>(value >> 8);
    ++programs_;
    write_through(addr, 2);
    return true;
}

void ProgramFlash::read(uint32_t addr, void* buf, uint32_t n_bytes) const {
    auto* out = static_cast<uint8_t*>(buf);
    for (uint32_t i = 0; i < n_bytes; ++i) out[i] = addr + i < kBytes ? mem_[addr + i] : 0xFF;
}

bool ProgramFlash::attach_file(const std::string& path) {
    const int fd = open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0) throw std::runtime_error("cannot open the program flash file " + path + ": " + std::strerror(errno));
    struct stat st {};
    if (fstat(fd, &st) != 0) {
        close(fd);
        throw std::runtime_error("cannot stat " + path);
    }
    bool loaded = false;
    if (st.st_size == static_cast<off_t>(kBytes)) {
        loaded = pread(fd, mem_.data(), kBytes, 0) == static_cast<ssize_t>(kBytes);
    } else if (st.st_size != 0) {
        close(fd);
        throw std::runtime_error(path + " has " + std::to_string(st.st_size) + " B, a program flash has " +
                                 std::to_string(kBytes) + " B: remove it to start the unit from its factory image");
    }
    if (fd_ >= 0) close(fd_);
    fd_ = fd;
    if (!loaded) write_through(0, kBytes);
    return loaded;
}

void ProgramFlash::install(const std::vector<uint8_t>& image) {
    if (image.size() > boot::kAppSlotBytes) throw std::invalid_argument("the image does not fit the application slot");
    std::fill(mem_.begin() + boot::kAppSlotAddr, mem_.end(), 0xFF);
    std::copy(image.begin(), image.end(), mem_.begin() + boot::kAppSlotAddr);
    write_through(boot::kAppSlotAddr, boot::kAppSlotBytes);
}

void ProgramFlash::write_through(uint32_t addr, uint32_t n) {
    if (fd_ < 0) return;
    if (pwrite(fd_, mem_.data() + addr, n, addr) != static_cast<ssize_t>(n))
        throw std::runtime_error(std::string("program flash file: write failed: ") + std::strerror(errno));
}

std::vector<uint8_t> make_host_image(const FirmwareVersion& v, uint32_t body_bytes, uint32_t seed,
                                     uint32_t schema_hash) {
    const uint32_t bytes = boot::kHeaderBytes + body_bytes;
    if (body_bytes < 8 || bytes > boot::kAppSlotBytes)
        throw std::invalid_argument("an image body of 8 B .. " +
                                    std::to_string(boot::kAppSlotBytes - boot::kHeaderBytes) +
                                    " B fits the slot (got " + std::to_string(body_bytes) + ")");
    std::vector<uint8_t> img(bytes, 0);
    uint32_t x = seed;
    for (uint32_t i = boot::kHeaderBytes; i < bytes; ++i) {
        x = x * 1103515245u + 12345u;
        img[i] = static_cast<uint8_t>(x >> 16);
    }
    boot::AppHeader h;
    h.magic = boot::kAppMagic;
    h.format = boot::kHeaderFormat;
    h.header_bytes = boot::kHeaderBytes;
    h.image_bytes = bytes;
    h.body_crc32 = boot::crc32(0, img.data() + boot::kHeaderBytes, body_bytes);
    h.schema_hash = schema_hash != 0 ? schema_hash : proto::kSchemaHash;
    h.fw_major = v.major;
    h.fw_minor = v.minor;
    h.fw_patch = v.patch;
    h.hw_revision = v.hw_revision;
    h.header_crc32 = boot::header_crc(h);
    std::memcpy(img.data(), &h, sizeof h);
    return img;
}

namespace {
// As feeder-boot's main: the update record is read first; update mode answers at the open
// transfer's address, else the application's (the mailbox), else 247.
boot::BootIdentity mounted_identity(boot::Updater& u, uint8_t asked_at, uint32_t serial) {
    u.mount();
    uint8_t address = asked_at;
    if (u.open() && u.request().unit_address != 0) address = u.request().unit_address;
    if (address == 0) address = kMbMaxUnitAddress;
    boot::BootIdentity id;
    id.unit_id = address;
    id.serial = serial;
    id.fw_major = 1;  // the bootloader's own version (boot_main.cpp): never an application's
    return id;
}
}  // namespace

HostBootloader::HostBootloader(FlashDevice& program, uint8_t asked_at, uint32_t serial, boot::AppCheck app,
                               uint32_t baud)
    : updater(program), id(mounted_identity(updater, asked_at, serial)), bank(updater, id, app) {
    slave.configure(id.unit_id, baud, &bank);
}

void write_factory_config(HostBoard& b, const AppConfig& cfg, uint8_t address) {
    DispenserApp app;
    if (!app.configure(cfg, nullptr)) throw std::runtime_error("the commissioned configuration is not valid");
    UnitIdentity id;
    id.unit_id = address;
    DispenserRegisters bank(app, id);
    // the very store a commit on the unit writes through: the same record, schema hash included
    FlashJournal j;
    JournalConfigStore store(j);
    if (j.mount(b.storage) != FlashJournal::Status::kOk ||
        !store.save(bank.active_image(), DispenserRegisters::kConfigWords, 1))
        throw std::runtime_error("cannot write the configuration into the flash journal");
}

HostUnit::HostUnit(uint32_t unique_id, const AppConfig& cfg, uint8_t address, uint32_t baud) : baud_(baud) {
    board_.unique_id = unique_id;
    write_factory_config(board_, cfg, address);
    board_.program.install(make_host_image(kImageVersion, 4096));
    power_up();
}

HostUnit::HostUnit(uint32_t unique_id, Blank blank, uint32_t baud) : baud_(baud) {
    board_.unique_id = unique_id;
    board_.address_switches = blank.switch_address;
    board_.program.install(make_host_image(kImageVersion, 4096));
    power_up();
}

bool HostUnit::attach_program_file(const std::string& path) {
    const bool loaded = board_.program.attach_file(path);
    power_up();
    return loaded;
}

void HostUnit::power_down() {
    fw_.reset();
    boot_.reset();
    board_.mailbox = boot::BootMailbox{};
    board_.reset_requested = false;
    powered_ = false;
}

void HostUnit::power_up() {
    select_board(&board_);
    board_.rx.clear();
    board_.tx.clear();
    board_.sent = false;
    board_.tick_pending = false;
    board_.reset_requested = false;
    board_.command = ActuatorCommand{};
    fw_.reset();
    boot_.reset();
    powered_ = true;
    // what feeder-boot does at every reset (firmware/boot/arm/boot_main.cpp), over this board's flash
    const uint8_t asked_at = boot::mailbox_take(board_.mailbox);
    const boot::BootDecision d = boot::decide_boot(board_.program, asked_at != 0);
    if (d.action == boot::BootAction::kJumpToApp && boot::check_app(board_.program, &image_) == boot::AppCheck::kOk) {
        // the host cannot run the ARM image: it runs the host firmware as the image's version
        fw_ = std::make_unique<Firmware>();
        const FirmwareVersion v{image_.fw_major, image_.fw_minor, image_.fw_patch, image_.hw_revision};
        fw_->boot(hal::init(), v, baud_);
        hal::booted(fw_->configured(), static_cast<uint8_t>(fw_->mount_status()));
    } else {
        image_ = boot::AppHeader{};
        boot_ = std::make_unique<HostBootloader>(board_.program, asked_at, board_.unique_id, d.app, baud_);
    }
    ++boots_;
    select_board(nullptr);
}

void HostUnit::reset_if_requested() {
    if (board_.reset_requested) power_up();
}

ActuatorCommand HostUnit::tick(const SensorSample& s, uint32_t now_us) {
    if (boot_) {
        // the bootloader's loop runs all the time (its slave keeps the line's silences); an answer
        // it made now goes out with the next poll()
        std::vector<uint8_t> o = poll(now_us);
        board_.tx.insert(board_.tx.end(), o.begin(), o.end());
        return ActuatorCommand{};  // the bootloader drives every output off
    }
    if (!fw_) return ActuatorCommand{};
    select_board(&board_);
    board_.sample = s;
    board_.now_us = now_us;
    board_.tick_pending = true;
    fw_->poll();
    select_board(nullptr);
    const ActuatorCommand c = board_.command;
    reset_if_requested();
    return c;
}

void HostUnit::receive(const uint8_t* data, size_t n, uint32_t now_us, uint32_t char_us) {
    if (!powered_) return;
    for (size_t i = 0; i < n; ++i) board_.rx.emplace_back(data[i], now_us - static_cast<uint32_t>(n - 1 - i) * char_us);
}

std::vector<uint8_t> HostUnit::poll(uint32_t now_us) {
    std::vector<uint8_t> out;
    if (boot_) {
        out.swap(board_.tx);
        // feeder-boot's loop: bytes in, frame end on t3.5, the answer out, then the reset it asked for
        HostBootloader& b = *boot_;
        while (!board_.rx.empty()) {
            b.slave.on_byte(board_.rx.front().first, board_.rx.front().second);
            board_.rx.pop_front();
        }
        b.slave.poll(now_us);
        const uint8_t* tx = nullptr;
        size_t n = 0;
        if (b.slave.take_response(tx, n)) {
            out.insert(out.end(), tx, tx + n);
            b.slave.on_tx_complete();
            if (b.bank.reset_requested()) power_up();
        }
        return out;
    }
    if (!fw_) return out;
    select_board(&board_);
    board_.now_us = now_us;
    fw_->poll();
    out.swap(board_.tx);
    select_board(nullptr);
    reset_if_requested();
    return out;
}

}  // namespace feeder::board

namespace feeder::hal {

using board::HostBoard;

ResetCause init() { return ResetCause::kPowerOn; }
uint32_t now_us() { return board::selected().now_us; }
bool take_tick() {
    HostBoard& b = board::selected();
    const bool t = b.tick_pending;
    b.tick_pending = false;
    return t;
}
uint32_t missed_ticks() { return 0; }
void idle() {}  // the simulation's loop is the clock
SensorSample read_sensors() { return board::selected().sample; }
void drive(const ActuatorCommand& cmd) { board::selected().command = cmd; }
void safe_outputs() {
    if (HostBoard* b = board::g_board) b->command = ActuatorCommand{};
}
void bus_open(uint32_t) {}
bool bus_receive(uint8_t* byte, uint32_t* at_us) {
    HostBoard& b = board::selected();
    if (b.rx.empty()) return false;
    *byte = b.rx.front().first;
    *at_us = b.rx.front().second;
    b.rx.pop_front();
    return true;
}
bool bus_send(const uint8_t* data, uint16_t n) {
    HostBoard& b = board::selected();
    b.tx.insert(b.tx.end(), data, data + n);
    b.sent = true;  // a pty takes the frame at once
    return true;
}
bool bus_sent() {
    HostBoard& b = board::selected();
    const bool s = b.sent;
    b.sent = false;
    return s;
}
// The host's bootloader hand-over: the mailbox as on the chip, then the reset HostUnit makes
// once this pass of the main loop is over (the chip's never returns).
void enter_bootloader(uint8_t unit_address) {
    HostBoard& b = board::selected();
    boot::mailbox_request(b.mailbox, unit_address);
    b.reset_requested = true;
}
void watchdog_start() {}
void watchdog_kick() {}
board::FlashDevice& storage() { return board::selected().storage; }
uint32_t unique_id() { return board::selected().unique_id; }
uint8_t address_switches() { return board::selected().address_switches; }
uint32_t cycles() { return 0; }
uint32_t stack_used_bytes() { return 0; }
void report(const TickReport&) {}
void booted(bool, uint8_t) {}

}  // namespace feeder::hal
