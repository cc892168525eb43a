// The CANopen / CiA 406 codec against frames written out by hand from CiA 301 and the protocol
// reference (shared/reference/protocols.md), never from the encoder under test.
#include "drivers/cia406.hpp"

#include <array>
#include <vector>

#include <gtest/gtest.h>

#include "drivers/can_frame.hpp"

namespace vset::drivers {
namespace {

using namespace cia406;

CanFrame frame(std::uint32_t id, std::vector<std::uint8_t> bytes) {
    return CanFrame::base(id, bytes);
}

void expect_frame(const CanFrame& f, std::uint32_t id, std::vector<std::uint8_t> bytes) {
    EXPECT_EQ(f.id, id);
    EXPECT_FALSE(f.extended);
    EXPECT_FALSE(f.remote);
    ASSERT_EQ(f.length, bytes.size());
    for (std::size_t i = 0; i < bytes.size(); ++i) {
        EXPECT_EQ(f.data[i], bytes[i]) << "byte " << i;
    }
    for (std::size_t i = bytes.size(); i < 8; ++i) {
        EXPECT_EQ(f.data[i], 0) << "byte " << i << " past the length";
    }
}

TEST(Cia406Nmt, StartStopFrames) {
    // NMT: COB-ID 0, data `command node`; 0x01 start, 0x02 stop, 0x80 pre-operational.
    expect_frame(nmt(NmtCommand::start, 5), 0x000, {0x01, 0x05});
    expect_frame(nmt(NmtCommand::start, 0), 0x000, {0x01, 0x00});
    expect_frame(nmt(NmtCommand::stop, 127), 0x000, {0x02, 0x7F});
    expect_frame(nmt(NmtCommand::enter_pre_operational, 3), 0x000, {0x80, 0x03});
    expect_frame(nmt(NmtCommand::reset_node, 3), 0x000, {0x81, 0x03});
    expect_frame(nmt(NmtCommand::reset_communication, 3), 0x000, {0x82, 0x03});
    EXPECT_EQ(nmt_command_name(0x01), "start");
    EXPECT_EQ(nmt_command_name(0x02), "stop");
    EXPECT_EQ(nmt_command_name(0x80), "enter pre-operational");
    EXPECT_EQ(nmt_command_name(0x33), "");
}

TEST(Cia406Nmt, HeartbeatAndBootUp) {
    expect_frame(heartbeat(5, NmtState::boot_up), 0x705, {0x00});
    expect_frame(heartbeat(5, NmtState::operational), 0x705, {0x05});
    expect_frame(heartbeat(127, NmtState::pre_operational), 0x77F, {0x7F});
    expect_frame(heartbeat(1, NmtState::stopped), 0x701, {0x04});
    EXPECT_EQ(nmt_state_name(0x00), "boot-up");
    EXPECT_EQ(nmt_state_name(0x05), "operational");
    EXPECT_EQ(nmt_state_name(0x85), "operational");  // toggle bit of node guarding ignored
    EXPECT_EQ(nmt_state_name(0x7F), "pre-operational");
    EXPECT_EQ(nmt_state_name(0x04), "stopped");
    EXPECT_EQ(nmt_state_name(0x06), "");
    expect_frame(sync(), 0x080, {});
}

TEST(Cia406Sdo, ExpeditedDownloadOfTheCyclicTimer) {
    // ccs 1 << 5 | n (4 - 2 bytes = 2) << 2 | e | s = 0x20 | 0x08 | 0x02 | 0x01 = 0x2B;
    // index 0x6200 little-endian, subindex 0, value 10 ms.
    expect_frame(sdo_download(5, 0x6200, 0, 10, 2), 0x605, {0x2B, 0x00, 0x62, 0x00, 0x0A, 0x00, 0x00, 0x00});
    // 1 byte: 0x2F; 4 bytes: 0x23 (n = 0); 3 bytes: 0x27.
    expect_frame(sdo_download(1, 0x2000, 3, 0xAB, 1), 0x601, {0x2F, 0x00, 0x20, 0x03, 0xAB, 0, 0, 0});
    expect_frame(sdo_download(1, 0x6003, 0, 0x12345678, 4), 0x601, {0x23, 0x03, 0x60, 0x00, 0x78, 0x56, 0x34, 0x12});
    expect_frame(sdo_download(1, 0x6003, 0, 0x12345678, 3), 0x601, {0x27, 0x03, 0x60, 0x00, 0x78, 0x56, 0x34, 0x00});
    // A value wider than the size is cut to it.
    expect_frame(sdo_download(2, 0x6200, 0, 0x12345, 2), 0x602, {0x2B, 0x00, 0x62, 0x00, 0x45, 0x23, 0x00, 0x00});
}

TEST(Cia406Sdo, UploadRequestAndResponses) {
    expect_frame(sdo_upload(5, 0x6001, 0), 0x605, {0x40, 0x01, 0x60, 0x00, 0, 0, 0, 0});
    // scs 2 << 5 | n 0 | e | s = 0x43, value 4096 = 00 10 00 00.
    expect_frame(sdo_upload_response(5, 0x6001, 0, 4096, 4), 0x585, {0x43, 0x01, 0x60, 0x00, 0x00, 0x10, 0x00, 0x00});
    expect_frame(sdo_upload_response(5, 0x6200, 0, 20, 2), 0x585, {0x4B, 0x00, 0x62, 0x00, 0x14, 0x00, 0x00, 0x00});
    expect_frame(sdo_download_response(5, 0x6200, 0), 0x585, {0x60, 0x00, 0x62, 0x00, 0, 0, 0, 0});
    // Abort "object does not exist" 0x06020000, little-endian.
    expect_frame(sdo_abort(5, true, 0x6543, 1, 0x06020000), 0x585, {0x80, 0x43, 0x65, 0x01, 0x00, 0x00, 0x02, 0x06});
    expect_frame(sdo_abort(5, false, 0x6543, 1, 0x05040000), 0x605, {0x80, 0x43, 0x65, 0x01, 0x00, 0x00, 0x04, 0x05});
}

TEST(Cia406Sdo, DecodesServerFrames) {
    auto up = decode_sdo(frame(0x585, {0x43, 0x01, 0x60, 0x00, 0x00, 0x10, 0x00, 0x00}), true);
    ASSERT_TRUE(up);
    EXPECT_EQ(up->kind, Sdo::Kind::upload_response);
    EXPECT_EQ(up->index, 0x6001);
    EXPECT_EQ(up->subindex, 0);
    EXPECT_EQ(up->value, 4096u);
    EXPECT_EQ(up->size, 4);
    // 0x4F: one byte, the rest of the data is ignored.
    auto one = decode_sdo(frame(0x585, {0x4F, 0x00, 0x62, 0x00, 0x0A, 0xEE, 0xEE, 0xEE}), true);
    ASSERT_TRUE(one);
    EXPECT_EQ(one->kind, Sdo::Kind::upload_response);
    EXPECT_EQ(one->value, 10u);
    EXPECT_EQ(one->size, 1);
    // 0x42: expedited, size not indicated: all 4 bytes.
    auto open = decode_sdo(frame(0x585, {0x42, 0x02, 0x60, 0x00, 0x00, 0x00, 0x00, 0x01}), true);
    ASSERT_TRUE(open);
    EXPECT_EQ(open->kind, Sdo::Kind::upload_response);
    EXPECT_EQ(open->value, 0x01000000u);
    EXPECT_EQ(open->size, 4);
    // 0x41: a segmented upload announcing 300 bytes.
    auto seg = decode_sdo(frame(0x585, {0x41, 0x08, 0x10, 0x00, 0x2C, 0x01, 0x00, 0x00}), true);
    ASSERT_TRUE(seg);
    EXPECT_EQ(seg->kind, Sdo::Kind::segmented);
    EXPECT_EQ(seg->value, 300u);
    auto ack = decode_sdo(frame(0x585, {0x60, 0x00, 0x62, 0x00, 0, 0, 0, 0}), true);
    ASSERT_TRUE(ack);
    EXPECT_EQ(ack->kind, Sdo::Kind::download_response);
    EXPECT_EQ(ack->index, 0x6200);
    auto ab = decode_sdo(frame(0x585, {0x80, 0x00, 0x62, 0x00, 0x30, 0x00, 0x09, 0x06}), true);
    ASSERT_TRUE(ab);
    EXPECT_EQ(ab->kind, Sdo::Kind::abort);
    EXPECT_EQ(ab->abort_code, 0x06090030u);
    auto weird = decode_sdo(frame(0x585, {0xE0, 0, 0, 0, 0, 0, 0, 0}), true);
    ASSERT_TRUE(weird);
    EXPECT_EQ(weird->kind, Sdo::Kind::unknown);
    // SDO frames are always 8 bytes.
    EXPECT_FALSE(decode_sdo(frame(0x585, {0x60, 0x00, 0x62, 0x00}), true));
    CanFrame rtr = frame(0x585, {});
    rtr.remote = true;
    rtr.length = 8;
    EXPECT_FALSE(decode_sdo(rtr, true));
}

TEST(Cia406Sdo, DecodesClientFrames) {
    auto dl = decode_sdo(frame(0x605, {0x2B, 0x00, 0x62, 0x00, 0x0A, 0x00, 0x00, 0x00}), false);
    ASSERT_TRUE(dl);
    EXPECT_EQ(dl->kind, Sdo::Kind::download_request);
    EXPECT_EQ(dl->index, 0x6200);
    EXPECT_EQ(dl->value, 10u);
    EXPECT_EQ(dl->size, 2);
    auto ul = decode_sdo(frame(0x605, {0x40, 0x02, 0x60, 0x00, 0, 0, 0, 0}), false);
    ASSERT_TRUE(ul);
    EXPECT_EQ(ul->kind, Sdo::Kind::upload_request);
    EXPECT_EQ(ul->index, 0x6002);
    // The same first byte means different things in the two directions: 0x60 from a client is
    // an upload segment request (ccs 3), not a download response.
    auto seg = decode_sdo(frame(0x605, {0x60, 0x00, 0x62, 0x00, 0, 0, 0, 0}), false);
    ASSERT_TRUE(seg);
    EXPECT_EQ(seg->kind, Sdo::Kind::segmented);
}

TEST(Cia406Emcy, EncodesAndDecodes) {
    Emergency e;
    e.error_code = 0x4210;  // temperature
    e.error_register = 0x09;
    e.vendor = {1, 2, 3, 4, 5};
    expect_frame(emergency(5, e), 0x085, {0x10, 0x42, 0x09, 1, 2, 3, 4, 5});
    auto d = decode_emergency(frame(0x085, {0x00, 0x81, 0x11, 0xAA}));
    ASSERT_TRUE(d);
    EXPECT_EQ(d->error_code, 0x8100);
    EXPECT_EQ(d->error_register, 0x11);
    EXPECT_EQ(d->vendor[0], 0xAA);
    EXPECT_EQ(d->vendor[1], 0);
    EXPECT_FALSE(decode_emergency(frame(0x085, {0x00, 0x81})));
}

TEST(Cia406Position, TheReferenceVector) {
    // protocols.md: TPDO1 from node 5 with position 0x00012345 is t185 4 45230100.
    const CanFrame f = position_pdo(0x185, 0x00012345, PositionMapping{});
    expect_frame(f, 0x185, {0x45, 0x23, 0x01, 0x00});
    auto p = decode_position(frame(0x185, {0x45, 0x23, 0x01, 0x00}), PositionMapping{});
    ASSERT_TRUE(p);
    EXPECT_EQ(*p, 0x00012345u);
    auto top = decode_position(frame(0x185, {0xFF, 0xFF, 0xFF, 0xFF}), PositionMapping{});
    ASSERT_TRUE(top);
    EXPECT_EQ(*top, 0xFFFFFFFFu);
}

TEST(Cia406Position, OffsetsAndSizes) {
    // A vendor that puts a status word in bytes 0..1 and a 24-bit position in bytes 2..4.
    const PositionMapping m{2, 3};
    auto p = decode_position(frame(0x281, {0xEE, 0xEE, 0x01, 0x02, 0x03, 0xEE}), m);
    ASSERT_TRUE(p);
    EXPECT_EQ(*p, 0x030201u);
    expect_frame(position_pdo(0x281, 0xFF030201, m), 0x281, {0x00, 0x00, 0x01, 0x02, 0x03});
    // Too short for the mapping, and remote frames, have no position.
    EXPECT_FALSE(decode_position(frame(0x281, {0xEE, 0xEE, 0x01, 0x02}), m));
    EXPECT_FALSE(decode_position(frame(0x185, {0x45, 0x23, 0x01}), PositionMapping{}));
    CanFrame rtr = frame(0x185, {});
    rtr.remote = true;
    rtr.length = 4;
    EXPECT_FALSE(decode_position(rtr, PositionMapping{}));
    // Longer frames are fine: the rest is other mapped data (speed 0x6030 in bytes 4..5).
    auto longer = decode_position(frame(0x185, {0x10, 0x00, 0x00, 0x00, 0x05, 0x00}), PositionMapping{});
    ASSERT_TRUE(longer);
    EXPECT_EQ(*longer, 16u);
    auto one = decode_position(frame(0x185, {0x80}), PositionMapping{0, 1});
    ASSERT_TRUE(one);
    EXPECT_EQ(*one, 0x80u);
}

TEST(Cia406Classify, PredefinedConnectionSet) {
    struct Case {
        std::uint32_t id;
        Function function;
        int node;
        int pdo;
    };
    const Case cases[] = {
        {0x000, Function::nmt, 0, 0},         {0x080, Function::sync, 0, 0},      {0x081, Function::emcy, 1, 0},
        {0x0FF, Function::emcy, 127, 0},      {0x100, Function::time, 0, 0},      {0x185, Function::tpdo, 5, 1},
        {0x285, Function::tpdo, 5, 2},        {0x385, Function::tpdo, 5, 3},      {0x4FF, Function::tpdo, 127, 4},
        {0x205, Function::rpdo, 5, 1},        {0x505, Function::rpdo, 5, 4},      {0x585, Function::sdo_response, 5, 0},
        {0x605, Function::sdo_request, 5, 0}, {0x705, Function::heartbeat, 5, 0}, {0x180, Function::other, 0, 0},
        {0x700, Function::other, 0, 0},       {0x7E5, Function::other, 0, 0},     {0x685, Function::other, 0, 0},
        {0x800, Function::other, 0, 0},
    };
    for (const Case& c : cases) {
        const CobId k = classify(c.id);
        EXPECT_EQ(k.function, c.function) << std::hex << c.id;
        EXPECT_EQ(k.node, c.node) << std::hex << c.id;
        EXPECT_EQ(k.pdo, c.pdo) << std::hex << c.id;
    }
    EXPECT_EQ(function_name(Function::tpdo), "tpdo");
    EXPECT_EQ(function_name(Function::sdo_response), "sdo_response");
}

}  // namespace
}  // namespace vset::drivers
