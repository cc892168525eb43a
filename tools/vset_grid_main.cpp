// vset-grid: the tracking grid ([grid], tracking/grid_board.hpp) as a printable image and its
// geometry as JSON, so the board on the wall is the board the tracker looks for.
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "config/reader.hpp"
#include "tracking/grid_board.hpp"

namespace {

using vset::tracking::GridBoard;
using vset::tracking::GridBoardSettings;

constexpr int kExitOk = 0;
constexpr int kExitWrite = 1;   // the image or the JSON could not be written
constexpr int kExitConfig = 2;  // the config is unreadable or its [grid] is wrong
constexpr int kExitUsage = 64;  // EX_USAGE

constexpr double kDefaultDpi = 25.4;  // one pixel per millimetre

const char* const kUsage =
    "usage: vset-grid [--config FILE] [--dpi N] --png OUT.png [--geometry OUT.json] [--grey]\n"
    "\n"
    "Writes the tracking grid of FILE's [grid] table (without --config, or without [grid]: the\n"
    "default board) as a printable image, and its geometry as JSON.\n"
    "\n"
    "  --config FILE      the daemon's TOML config; only its [grid] table is read\n"
    "  --dpi N            dots per inch of the board's physical size (default 25.4: 1 px per mm)\n"
    "  --png OUT.png      the image: sRGB in the board's two greens (ink and paper)\n"
    "  --grey             black on white instead (ink 0, paper 255), as OpenCV draws a ChArUco board\n"
    "  --geometry OUT.json  squares, sizes, dictionary, placement in the world, tones, every\n"
    "                     marker's corners and every ChArUco corner in board and world metres,\n"
    "                     and the image's size in pixels\n"
    "  --help             this text\n"
    "\n"
    "Exit status: 0 success, 1 an output could not be written, 2 the config is unreadable or its\n"
    "[grid] is wrong (the error names the file, line and key), 64 bad options.\n";

[[noreturn]] void usage_error(const std::string& what) {
    std::fprintf(stderr, "vset-grid: %s\n%s", what.c_str(), kUsage);
    std::exit(kExitUsage);
}

bool ends_with_png(const std::string& path) {
    if (path.size() < 4) {
        return false;
    }
    std::string tail = path.substr(path.size() - 4);
    for (char& c : tail) {
        c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    }
    return tail == ".png";
}

nlohmann::json vec(const glm::dvec3& v) {
    return nlohmann::json::array({v.x, v.y, v.z});
}

nlohmann::json vec(const glm::dvec2& v) {
    return nlohmann::json::array({v.x, v.y});
}

nlohmann::json rgb(const vset::Rgb& c) {
    return nlohmann::json::array({c.r, c.g, c.b});
}

nlohmann::json geometry(const GridBoard& board, const cv::Mat& image, double dpi, bool grey) {
    const GridBoardSettings& s = board.settings();
    const glm::dvec3 origin = board.board_to_world(0.0, 0.0);
    nlohmann::json j;
    j["squares"] = {s.squares_x, s.squares_y};
    j["square_m"] = s.square_m;
    j["marker_m"] = s.marker_m;
    j["dictionary"] = s.dictionary;
    j["size_m"] = {board.width_m(), board.height_m()};
    // Placement: the top-left corner as printed and the unit world directions of board x and y.
    j["origin"] = vec(origin);
    j["right"] = vec(board.board_to_world(1.0, 0.0) - origin);
    j["down"] = vec(board.board_to_world(0.0, 1.0) - origin);
    j["normal"] = vec(board.normal());
    j["ink"] = rgb(s.ink);  // linear RGB
    j["paper"] = rgb(s.paper);
    j["image"] = {{"width_px", image.cols}, {"height_px", image.rows}, {"dpi", dpi}, {"tones", !grey}};
    nlohmann::json markers = nlohmann::json::array();
    const auto& object = board.charuco()->objPoints;
    const auto& ids = board.charuco()->ids;
    for (std::size_t m = 0; m < ids.size(); ++m) {
        nlohmann::json on_board = nlohmann::json::array(), in_world = nlohmann::json::array();
        for (const cv::Point3f& p : object[m]) {  // top left, top right, bottom right, bottom left
            on_board.push_back(vec(glm::dvec2(p.x, p.y)));
            in_world.push_back(vec(board.board_to_world(p.x, p.y)));
        }
        markers.push_back({{"id", ids[m]}, {"board", on_board}, {"world", in_world}});
    }
    j["marker_count"] = board.marker_count();
    j["markers"] = markers;
    nlohmann::json corners = nlohmann::json::array();
    for (int id = 0; id < board.corner_count(); ++id) {
        corners.push_back({{"id", id}, {"board", vec(board.corner_board(id))}, {"world", vec(board.corner_world(id))}});
    }
    j["corner_count"] = board.corner_count();
    j["corners"] = corners;
    return j;
}

}  // namespace

int main(int argc, char** argv) {
    std::optional<std::string> config_path, png_path, json_path;
    double dpi = kDefaultDpi;
    bool grey = false;
    for (int i = 1; i < argc; ++i) {
        const std::string arg = argv[i];
        auto value = [&]() -> std::string {
            if (i + 1 >= argc) {
                usage_error(arg + " needs a value");
            }
            return argv[++i];
        };
        if (arg == "--help" || arg == "-h") {
            std::fputs(kUsage, stdout);
            return kExitOk;
        } else if (arg == "--config") {
            config_path = value();
        } else if (arg == "--png") {
            png_path = value();
        } else if (arg == "--geometry") {
            json_path = value();
        } else if (arg == "--grey") {
            grey = true;
        } else if (arg == "--dpi") {
            const std::string text = value();
            char* end = nullptr;
            errno = 0;
            dpi = std::strtod(text.c_str(), &end);
            if (text.empty() || *end != '\0' || errno != 0 || !std::isfinite(dpi) || !(dpi > 0.0) || dpi > 10000.0) {
                usage_error("--dpi wants a number of dots per inch in (0, 10000], not \"" + text + "\"");
            }
        } else {
            usage_error("unknown option \"" + arg + "\"");
        }
    }
    if (!png_path) {
        usage_error("--png OUT.png is required");
    }
    if (!ends_with_png(*png_path)) {
        usage_error("--png wants a file name ending in .png, not \"" + *png_path + "\"");
    }

    GridBoardSettings settings;
    if (config_path) {
        try {
            const auto doc = vset::config::Document::parse_file(*config_path);
            auto root = doc->root();
            if (auto grid = root.table("grid")) {
                settings = vset::tracking::grid_board_settings_from(*grid);
            }
        } catch (const vset::config::ConfigError& e) {
            std::fprintf(stderr, "vset-grid: %s\n", e.what());
            return kExitConfig;
        }
    }
    const GridBoard board(settings);

    cv::Mat image;
    try {
        image = board.print(dpi, !grey);
    } catch (const std::invalid_argument& e) {
        usage_error(e.what());  // too many pixels for this dpi
    }
    try {
        if (!cv::imwrite(*png_path, image)) {
            std::fprintf(stderr, "vset-grid: cannot write %s\n", png_path->c_str());
            return kExitWrite;
        }
    } catch (const cv::Exception& e) {
        std::fprintf(stderr, "vset-grid: cannot write %s: %s\n", png_path->c_str(), e.what());
        return kExitWrite;
    }
    if (json_path) {
        std::ofstream out(*json_path);
        out << geometry(board, image, dpi, grey).dump(2) << '\n';
        out.close();
        if (!out) {
            std::fprintf(stderr, "vset-grid: cannot write %s\n", json_path->c_str());
            return kExitWrite;
        }
    }
    std::printf(
        "vset-grid: %d x %d squares of %g m (%g x %g m), %d markers (%s), %d corners: %s, %d x %d px at %g dpi%s%s\n",
        settings.squares_x, settings.squares_y, settings.square_m, board.width_m(), board.height_m(),
        board.marker_count(), settings.dictionary.c_str(), board.corner_count(), png_path->c_str(), image.cols,
        image.rows, dpi, grey ? ", black and white" : ", in the two greens",
        json_path ? (", geometry in " + *json_path).c_str() : "");
    return kExitOk;
}
