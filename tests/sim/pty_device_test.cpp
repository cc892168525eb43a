// The simulated serial device's pty and its by-id style link.
#include "sim/pty_device.hpp"

#include <unistd.h>

#include <filesystem>
#include <string>

#include <gtest/gtest.h>

namespace vset::sim {
namespace {

class Silent final : public PtyBehaviour {
public:
    void on_plug() override { ++plugs; }
    void on_input(std::span<const std::uint8_t>, PtyDevice&) override {}
    MonoInstant on_tick(MonoInstant now, PtyDevice&) override { return now + Duration::from_ms(10.0); }
    int plugs = 0;
};

std::string link_path() {
    return (std::filesystem::temp_directory_path() / ("vset-pty-link-" + std::to_string(::getpid()))).string();
}

TEST(PtyDevice, KeepsTheLinkPointingAtTheCurrentSlave) {
    Silent b;
    const std::string link = link_path();
    {
        PtyDevice dev("test device", b, link);
        EXPECT_EQ(b.plugs, 1);
        ASSERT_TRUE(std::filesystem::is_symlink(link));
        EXPECT_EQ(std::filesystem::read_symlink(link).string(), dev.slave_path());

        dev.unplug();
        EXPECT_FALSE(dev.plugged());
        EXPECT_FALSE(std::filesystem::exists(std::filesystem::symlink_status(link)));  // gone, like udev's

        dev.replug();
        EXPECT_EQ(b.plugs, 2);
        ASSERT_TRUE(std::filesystem::is_symlink(link));
        EXPECT_EQ(std::filesystem::read_symlink(link).string(), dev.slave_path());
    }
    EXPECT_FALSE(std::filesystem::exists(std::filesystem::symlink_status(link)));  // removed with the device
}

TEST(PtyDevice, WritingWhileUnpluggedIsCountedNotACrash) {
    Silent b;
    PtyDevice dev("test device", b);
    dev.unplug();
    const std::uint8_t bytes[] = {1, 2, 3};
    // write() is for behaviour callbacks; with the pty closed it must fail cleanly.
    EXPECT_FALSE(dev.write(bytes));
    EXPECT_EQ(dev.write_errors(), 1u);
}

}  // namespace
}  // namespace vset::sim
