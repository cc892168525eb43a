// vsetd --capture-clean-plate: the plate of the empty screen for the clean-plate keyer, made by
// the daemon from its own configured input, so it is exactly what the keyer will see.
#include <chrono>
#include <cstdio>
#include <exception>
#include <string>
#include <thread>
#include <vector>

#include "config/reader.hpp"
#include "core/log.hpp"
#include "core/time.hpp"
#include "daemon/daemon.hpp"
#include "render/clean_plate_file.hpp"
#include "render/keyers.hpp"

namespace vset::daemon {

namespace {

// How long the input may deliver nothing before the capture gives up (a camera that is not
// plugged in, a format it does not send).
constexpr std::chrono::seconds kQuietLimit{2};

}  // namespace

int capture_clean_plate(const Options& options) {
    Studio studio;
    try {
        // The plate named in the config may not exist yet: this run makes it.
        studio = load_config(options.config_file, LoadOptions{.load_clean_plate = false});
    } catch (const config::ConfigError& e) {
        log::error(e.what());
        return kExitConfig;
    } catch (const std::exception& e) {
        log::error(e.what());
        return kExitDevice;
    }
    if (!studio.input) {
        log::error("--capture-clean-plate: the config has no video input ([input]) to capture the plate from");
        return kExitConfig;
    }
    const int wanted = options.plate_fields;
    std::vector<VideoField> fields(static_cast<std::size_t>(wanted));
    int taken = 0;
    int per_parity[2] = {0, 0};
    try {
        studio.input->start(studio.format);
        log::notice("capturing a clean plate: " + std::to_string(wanted) + " fields of \"" + studio.input->name() +
                    "\" (" + studio.format.name + "); keep the set clear of talent and props");
        std::int64_t next = -1;  // the next field index to take
        auto last_progress = std::chrono::steady_clock::now();
        while (taken < wanted) {
            const std::int64_t newest = studio.input->latest_index();
            if (next < 0 && newest >= 0) {
                next = newest;
            }
            bool progressed = false;
            // Every field in turn (both parities of a frame), not only the newest.
            while (next >= 0 && next <= newest && taken < wanted) {
                VideoField& f = fields[static_cast<std::size_t>(taken)];
                if (studio.input->take_field(next, f)) {
                    ++per_parity[f.parity != 0 ? 1 : 0];
                    ++taken;
                    progressed = true;
                }
                ++next;
            }
            const auto now = std::chrono::steady_clock::now();
            if (progressed) {
                last_progress = now;
            } else if (now - last_progress > kQuietLimit) {
                studio.input->stop();
                log::error("--capture-clean-plate: the input \"" + studio.input->name() + "\" delivered no field for " +
                           std::to_string(kQuietLimit.count()) + " s (" + std::to_string(taken) + " of " +
                           std::to_string(wanted) + " captured)");
                return kExitDevice;
            } else {
                std::this_thread::sleep_for(std::chrono::milliseconds(2));
            }
        }
        studio.input->stop();
    } catch (const std::exception& e) {
        log::error(e.what());
        return kExitDevice;
    }
    try {
        const render::CleanPlate plate = render::clean_plate_from_fields(fields, studio.format.matrix);
        render::save_clean_plate(options.capture_clean_plate, plate, studio.format);
        // What the keyer will make of it: pixels that are not screen (a light stand, the talent
        // still on the set) are keyed against the configured backing instead.
        const render::CleanPlateKeyer keyer(studio.render.keyer, studio.format.matrix, plate);
        const double share = static_cast<double>(keyer.substituted_pixels()) /
                             (static_cast<double>(plate.even.total()) * (plate.odd.empty() ? 1.0 : 2.0));
        const cv::Scalar mean = cv::mean(plate.even);
        char text[320];
        std::snprintf(text, sizeof text,
                      "clean plate %s: %d fields averaged (%d even, %d odd), mean linear RGB %.4f %.4f %.4f, "
                      "%.2f %% of pixels not screen-like",
                      options.capture_clean_plate.c_str(), taken, per_parity[0], per_parity[1], mean[0], mean[1],
                      mean[2], 100.0 * share);
        log::notice(text);
        if (share > 0.01) {
            log::warning("the plate has " + std::to_string(keyer.substituted_pixels()) +
                         " pixels that are not screen-like: is the set clear, is the screen lit? (the keyer uses the "
                         "configured backing there)");
        }
    } catch (const std::exception& e) {
        log::error(e.what());
        return kExitConfig;
    }
    return 0;
}

}  // namespace vset::daemon
