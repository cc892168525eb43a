#include "tracking/grid_board.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <glm/geometric.hpp>

#include "config/reader.hpp"
#include "core/parallel.hpp"

namespace vset::tracking {

namespace {

struct DictionaryName {
    const char* name;
    cv::aruco::PREDEFINED_DICTIONARY_NAME id;
};

constexpr DictionaryName kDictionaries[] = {
    {"4x4_50", cv::aruco::DICT_4X4_50},   {"4x4_100", cv::aruco::DICT_4X4_100},
    {"4x4_250", cv::aruco::DICT_4X4_250}, {"4x4_1000", cv::aruco::DICT_4X4_1000},
    {"5x5_50", cv::aruco::DICT_5X5_50},   {"5x5_100", cv::aruco::DICT_5X5_100},
    {"5x5_250", cv::aruco::DICT_5X5_250}, {"5x5_1000", cv::aruco::DICT_5X5_1000},
    {"6x6_50", cv::aruco::DICT_6X6_50},   {"6x6_100", cv::aruco::DICT_6X6_100},
    {"6x6_250", cv::aruco::DICT_6X6_250}, {"6x6_1000", cv::aruco::DICT_6X6_1000},
    {"7x7_50", cv::aruco::DICT_7X7_50},   {"7x7_100", cv::aruco::DICT_7X7_100},
    {"7x7_250", cv::aruco::DICT_7X7_250}, {"7x7_1000", cv::aruco::DICT_7X7_1000},
};

// Linear luminance (BT.709 weights): how different the two tones look to the detector.
double luminance(const Rgb& c) {
    return 0.2126 * c.r + 0.7152 * c.g + 0.0722 * c.b;
}

// Everything that makes a board impossible, as one message (empty: fine).
std::string board_problem(const GridBoardSettings& s) {
    if (s.squares_x < 2 || s.squares_y < 2) {
        return "a board needs at least 2 x 2 squares";
    }
    if (!(s.square_m > 0.0) || !(s.marker_m > 0.0) || s.marker_m >= s.square_m) {
        return "marker_m must be positive and smaller than square_m";
    }
    const auto it = std::find_if(std::begin(kDictionaries), std::end(kDictionaries),
                                 [&](const DictionaryName& d) { return s.dictionary == d.name; });
    if (it == std::end(kDictionaries)) {
        return "unknown dictionary \"" + s.dictionary + "\"";
    }
    const int markers = s.squares_x * s.squares_y / 2;
    const int codes = cv::aruco::getPredefinedDictionary(it->id)->bytesList.rows;
    if (markers > codes) {
        return std::to_string(s.squares_x) + " x " + std::to_string(s.squares_y) + " squares need " +
               std::to_string(markers) + " markers but dictionary " + s.dictionary + " has " + std::to_string(codes);
    }
    const double lr = glm::length(s.right), ld = glm::length(s.down);
    if (!(lr > 1e-9) || !(ld > 1e-9) || std::abs(glm::dot(s.right, s.down)) > 1e-6 * lr * ld) {
        return "right and down must be non-zero and orthogonal";
    }
    if (std::abs(luminance(s.paper) - luminance(s.ink)) < 0.02) {
        return "ink and paper must differ in luminance by at least 0.02 (linear) to be told apart";
    }
    return {};
}

glm::dvec3 vec3_from(config::Table& t, std::string_view key, const glm::dvec3& fallback, double limit) {
    const auto v = t.triple(key, {fallback.x, fallback.y, fallback.z}, -limit, limit);
    return glm::dvec3(v[0], v[1], v[2]);
}

}  // namespace

const std::vector<std::string>& grid_dictionary_names() {
    static const std::vector<std::string> names = [] {
        std::vector<std::string> n;
        for (const auto& d : kDictionaries) {
            n.emplace_back(d.name);
        }
        return n;
    }();
    return names;
}

GridBoardSettings grid_board_settings_from(config::Table& t) {
    GridBoardSettings s;
    if (t.has("squares")) {
        const auto sq = t.numbers("squares", 2, 2, 2, 200);
        if (sq[0] != std::floor(sq[0]) || sq[1] != std::floor(sq[1])) {
            t.fail("squares", "two whole numbers of squares [across, down]");
        }
        s.squares_x = static_cast<int>(sq[0]);
        s.squares_y = static_cast<int>(sq[1]);
    }
    s.square_m = t.number("square_m", s.square_m, 0.005, 5.0);
    s.marker_m = t.number("marker_m", s.marker_m, 0.004, 5.0);
    s.dictionary = t.string("dictionary", s.dictionary);
    s.origin = vec3_from(t, "origin", s.origin, 1000.0);
    s.right = vec3_from(t, "right", s.right, 1.0e6);
    s.down = vec3_from(t, "down", s.down, 1.0e6);
    s.ink = t.colour("ink", s.ink);
    s.paper = t.colour("paper", s.paper);
    const std::string problem = board_problem(s);
    if (!problem.empty()) {
        // Point at the key most likely at fault.
        const char* key = problem.find("dictionary") != std::string::npos   ? "dictionary"
                          : problem.find("marker_m") != std::string::npos   ? "marker_m"
                          : problem.find("orthogonal") != std::string::npos ? "down"
                          : problem.find("luminance") != std::string::npos  ? "paper"
                                                                            : "squares";
        t.fail(key, problem);
    }
    t.finish();
    return s;
}

GridBoard::GridBoard(const GridBoardSettings& settings) : settings_(settings) {
    const std::string problem = board_problem(settings_);
    if (!problem.empty()) {
        throw std::invalid_argument("grid board: " + problem);
    }
    const auto it = std::find_if(std::begin(kDictionaries), std::end(kDictionaries),
                                 [&](const DictionaryName& d) { return settings_.dictionary == d.name; });
    dictionary_ = cv::aruco::getPredefinedDictionary(it->id);
    board_ = cv::aruco::CharucoBoard::create(settings_.squares_x, settings_.squares_y,
                                             static_cast<float>(settings_.square_m),
                                             static_cast<float>(settings_.marker_m), dictionary_);
    right_ = glm::normalize(settings_.right);
    down_ = glm::normalize(settings_.down);
    normal_ = glm::cross(right_, down_);
    bits_ = dictionary_->markerSize;
    margin_m_ = 0.5 * (settings_.square_m - settings_.marker_m);
    cell_m_ = settings_.marker_m / (bits_ + 2);

    // Which square holds which marker, from OpenCV's own marker placement, and each marker's bits
    // in the orientation the detector reads (row 0 along corner 0 -> corner 1, the top edge).
    square_marker_.assign(static_cast<std::size_t>(settings_.squares_x * settings_.squares_y), -1);
    marker_bits_.resize(board_->ids.size() * static_cast<std::size_t>(bits_ * bits_));
    for (std::size_t m = 0; m < board_->ids.size(); ++m) {
        const cv::Point3f& tl = board_->objPoints[m][0];
        const int sx = static_cast<int>(std::floor(tl.x / settings_.square_m));
        const int sy = static_cast<int>(std::floor(tl.y / settings_.square_m));
        square_marker_[static_cast<std::size_t>(sy * settings_.squares_x + sx)] = static_cast<int>(m);
        const cv::Mat bits = cv::aruco::Dictionary::getBitsFromByteList(
            dictionary_->bytesList.rowRange(board_->ids[m], board_->ids[m] + 1), bits_);
        for (int r = 0; r < bits_; ++r) {
            for (int c = 0; c < bits_; ++c) {
                marker_bits_[m * static_cast<std::size_t>(bits_ * bits_) + static_cast<std::size_t>(r * bits_ + c)] =
                    bits.at<std::uint8_t>(r, c) ? 1 : 0;
            }
        }
    }
}

glm::dvec2 GridBoard::corner_board(int id) const {
    const cv::Point3f& p = board_->chessboardCorners.at(static_cast<std::size_t>(id));
    return glm::dvec2(p.x, p.y);
}

glm::dvec3 GridBoard::corner_world(int id) const {
    const glm::dvec2 b = corner_board(id);
    return board_to_world(b.x, b.y);
}

glm::dvec3 GridBoard::board_to_world(double x_m, double y_m) const {
    return settings_.origin + x_m * right_ + y_m * down_;
}

std::optional<glm::dvec2> GridBoard::intersect(const glm::dvec3& origin, const glm::dvec3& direction, double* s) const {
    const double denom = glm::dot(direction, normal_);
    if (std::abs(denom) < 1e-12) {
        return std::nullopt;
    }
    const double t = glm::dot(settings_.origin - origin, normal_) / denom;
    if (!(t > 0.0)) {
        return std::nullopt;
    }
    if (s) {
        *s = t;
    }
    const glm::dvec3 rel = origin + t * direction - settings_.origin;
    return glm::dvec2(glm::dot(rel, right_), glm::dot(rel, down_));
}

float GridBoard::paper_at(double x_m, double y_m) const {
    if (!contains(x_m, y_m)) {
        return 0.f;
    }
    const int sx = std::min(static_cast<int>(x_m / settings_.square_m), settings_.squares_x - 1);
    const int sy = std::min(static_cast<int>(y_m / settings_.square_m), settings_.squares_y - 1);
    const int m = square_marker_[static_cast<std::size_t>(sy * settings_.squares_x + sx)];
    if (m < 0) {
        return 0.f;  // an ink square of the chessboard
    }
    // Inside a paper square: paper margin, then the marker's ink border, then its bits.
    const double lx = x_m - sx * settings_.square_m - margin_m_;
    const double ly = y_m - sy * settings_.square_m - margin_m_;
    if (lx < 0.0 || ly < 0.0 || lx >= settings_.marker_m || ly >= settings_.marker_m) {
        return 1.f;
    }
    const int cx = std::min(static_cast<int>(lx / cell_m_), bits_ + 1);
    const int cy = std::min(static_cast<int>(ly / cell_m_), bits_ + 1);
    if (cx == 0 || cy == 0 || cx == bits_ + 1 || cy == bits_ + 1) {
        return 0.f;
    }
    return marker_bits_[static_cast<std::size_t>(m) * static_cast<std::size_t>(bits_ * bits_) +
                        static_cast<std::size_t>((cy - 1) * bits_ + (cx - 1))];
}

Rgb GridBoard::colour_at(double x_m, double y_m) const {
    const float p = paper_at(x_m, y_m);
    const Rgb& a = settings_.ink;
    const Rgb& b = settings_.paper;
    return Rgb{a.r + p * (b.r - a.r), a.g + p * (b.g - a.g), a.b + p * (b.b - a.b)};
}

cv::Mat GridBoard::print(double dpi, bool tones) const {
    if (!(dpi > 0.0)) {
        throw std::invalid_argument("grid print: dpi must be positive");
    }
    const double px_per_m = dpi / 0.0254;
    const int w = std::max(1, static_cast<int>(std::lround(width_m() * px_per_m)));
    const int h = std::max(1, static_cast<int>(std::lround(height_m() * px_per_m)));
    if (static_cast<double>(w) * h > 400e6) {
        throw std::invalid_argument("grid print: " + std::to_string(w) + " x " + std::to_string(h) +
                                    " pixels is too large; lower the dpi");
    }
    constexpr int kSub = 4;
    const double sx = width_m() / w, sy = height_m() / h;
    cv::Mat grey(h, w, CV_8UC1);
    vset::parallel_for(cv::Range(0, h), [&](const cv::Range& rows) {
        for (int r = rows.start; r < rows.end; ++r) {
            auto* out = grey.ptr<std::uint8_t>(r);
            for (int c = 0; c < w; ++c) {
                float sum = 0.f;
                for (int j = 0; j < kSub; ++j) {
                    for (int i = 0; i < kSub; ++i) {
                        sum += paper_at((c + (i + 0.5) / kSub) * sx, (r + (j + 0.5) / kSub) * sy);
                    }
                }
                out[c] = static_cast<std::uint8_t>(std::lround(255.f * sum / (kSub * kSub)));
            }
        }
    });
    if (!tones) {
        return grey;
    }
    // Mix in linear light, then encode for the printer's sRGB.
    std::uint8_t lut[256][3];
    for (int p = 0; p < 256; ++p) {
        const float f = static_cast<float>(p) / 255.f;
        const Rgb& a = settings_.ink;
        const Rgb& b = settings_.paper;
        const float rgb[3] = {a.r + f * (b.r - a.r), a.g + f * (b.g - a.g), a.b + f * (b.b - a.b)};
        for (int ch = 0; ch < 3; ++ch) {
            const float v = rgb[ch] <= 0.0031308f ? 12.92f * rgb[ch] : 1.055f * std::pow(rgb[ch], 1.f / 2.4f) - 0.055f;
            lut[p][2 - ch] = static_cast<std::uint8_t>(std::lround(255.f * std::clamp(v, 0.f, 1.f)));  // BGR
        }
    }
    cv::Mat bgr(h, w, CV_8UC3);
    for (int r = 0; r < h; ++r) {
        const auto* in = grey.ptr<std::uint8_t>(r);
        auto* out = bgr.ptr<std::uint8_t>(r);
        for (int c = 0; c < w; ++c) {
            std::copy_n(lut[in[c]], 3, out + 3 * c);
        }
    }
    return bgr;
}

}  // namespace vset::tracking
