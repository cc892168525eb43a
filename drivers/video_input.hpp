// Live video in: the interface a capture device (V4L2, later) and the simulated camera share.
#pragma once

#include <cstdint>
#include <string>

#include "core/image.hpp"
#include "core/video_format.hpp"

namespace vset::drivers {

struct VideoInputHealth {
    std::uint64_t fields_captured = 0;
    std::uint64_t fields_missing = 0;  // asked for by the field loop but not there in time
    std::uint64_t frames_dropped = 0;  // lost between the device and the input (sequence gaps)
    std::uint64_t signal_losses = 0;   // times the signal (or the device) went away
    std::uint64_t reopens = 0;         // attempts to open the device again after it went away
    bool signal_lost = false;          // no picture now: the loop shows the last field or a slate
    std::string state;
};

class VideoInput {
public:
    virtual ~VideoInput() = default;
    virtual const std::string& name() const = 0;
    // Starts capturing in `format`; throws DeviceError naming the device.
    virtual void start(const VideoFormat& format) = 0;
    virtual void stop() = 0;
    // Copies the field with absolute field-clock index `index` into `out` if it has been
    // captured; returns false when it is not (yet, or any more) available. Never blocks.
    // While its signal is lost an input may put a stand-in picture (a slate) into out.image and
    // still return false: the loop shows whatever `out` holds, but feeds no stamp to the genlock.
    virtual bool take_field(std::int64_t index, VideoField& out) = 0;
    // Index of the newest captured field; -1 before the first (and while the signal is lost).
    // Never blocks.
    virtual std::int64_t latest_index() const = 0;
    virtual VideoInputHealth health() const = 0;
};

}  // namespace vset::drivers
