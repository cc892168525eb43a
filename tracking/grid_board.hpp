// The tracking grid on the backing: a ChArUco board printed in two greens.
//
// A ChArUco board is a chessboard whose light squares carry ArUco markers: every marker names
// itself, so any patch of the board seen behind the talent says which chessboard corners it
// shows, and the corners (saddle points) refine to a small fraction of a pixel. Printed in two
// greens instead of black and white, it keys like the plain backing: the two tones ("ink" for
// the chessboard's black, "paper" for its white) are chosen with the same colour difference
// G - max(R, B), so a colour-difference keyer sees one screen while their luminance differs
// enough to recognise the pattern.
//
// Board coordinates are OpenCV's ChArUco object coordinates: metres from the board's top-left
// corner as printed, x to the right, y down, z = 0 on the board. [grid] places the board in the
// studio world by its top-left corner and the world directions of board x and y.
//
// [grid] keys (all optional):
//   squares = [30, 15]            chessboard squares across and down
//   square_m = 0.2                side of a chessboard square, metres
//   marker_m = 0.15               side of an ArUco marker (inside a paper square), metres
//   dictionary = "5x5_250"        ArUco dictionary: "4x4_50".."7x7_1000" (bits x bits _ count)
//   origin = [-3.0, 6.5, 3.2]     world position of the board's top-left corner, metres
//   right = [1, 0, 0]             world direction of board x (to the right as printed)
//   down = [0, 0, -1]             world direction of board y (down as printed), orthogonal to right
//   ink = [0.06, 0.42, 0.09]      linear RGB of the dark green (the chessboard's "black")
//   paper = [0.14, 0.50, 0.17]    linear RGB of the light green (the chessboard's "white")
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <glm/vec2.hpp>
#include <glm/vec3.hpp>
#include <opencv2/aruco/charuco.hpp>
#include <opencv2/core.hpp>

#include "core/colour.hpp"

namespace vset::config {
class Table;
}

namespace vset::tracking {

struct GridBoardSettings {
    int squares_x = 30;
    int squares_y = 15;
    double square_m = 0.2;
    double marker_m = 0.15;
    std::string dictionary = "5x5_250";  // 225 markers fit; fewer codes match faster
    glm::dvec3 origin{-3.0, 6.5, 3.2};
    glm::dvec3 right{1.0, 0.0, 0.0};
    glm::dvec3 down{0.0, 0.0, -1.0};
    Rgb ink{0.06f, 0.42f, 0.09f};
    Rgb paper{0.14f, 0.50f, 0.17f};
};

// Reads a [grid] table (see the header comment) and calls finish(). Rejects a board whose
// markers the dictionary cannot name, a marker that does not fit its square, axes that are not
// orthogonal, and two tones that are not distinguishable (luminance apart by less than 0.02).
GridBoardSettings grid_board_settings_from(config::Table& t);

// Names of the dictionaries grid_board_settings_from accepts, in OpenCV's order.
const std::vector<std::string>& grid_dictionary_names();

class GridBoard {
public:
    // Throws std::invalid_argument for settings grid_board_settings_from would reject.
    explicit GridBoard(const GridBoardSettings& settings);

    const GridBoardSettings& settings() const { return settings_; }
    const cv::Ptr<cv::aruco::CharucoBoard>& charuco() const { return board_; }
    const cv::Ptr<cv::aruco::Dictionary>& dictionary() const { return dictionary_; }

    double width_m() const { return settings_.squares_x * settings_.square_m; }
    double height_m() const { return settings_.squares_y * settings_.square_m; }
    int marker_count() const { return static_cast<int>(board_->ids.size()); }
    // ChArUco corners: the (squares_x - 1) * (squares_y - 1) inner chessboard corners, by id.
    int corner_count() const { return static_cast<int>(board_->chessboardCorners.size()); }
    glm::dvec2 corner_board(int id) const;
    glm::dvec3 corner_world(int id) const;

    glm::dvec3 board_to_world(double x_m, double y_m) const;
    // Unit normal right x down: for the default placement (0, 1, 0), into the wall, away from
    // the studio.
    glm::dvec3 normal() const { return normal_; }
    // Where the ray origin + s * direction (s > 0) meets the board plane, in board coordinates,
    // and the ray parameter s; nullopt when it meets the plane behind the origin or runs parallel
    // to it. The point may lie outside the board (check contains()).
    std::optional<glm::dvec2> intersect(const glm::dvec3& origin, const glm::dvec3& direction,
                                        double* s = nullptr) const;
    bool contains(double x_m, double y_m) const {
        return x_m >= 0.0 && y_m >= 0.0 && x_m < width_m() && y_m < height_m();
    }

    // The pattern at board coordinates: 1 on paper, 0 on ink. Outside the board: 0 (the board is
    // hung on a backing painted in ink). O(1): square, then marker cell, then bit.
    float paper_at(double x_m, double y_m) const;
    Rgb colour_at(double x_m, double y_m) const;

    // The printable board: `dpi` dots per inch of the board's physical size, each pixel the mean
    // of 4 x 4 samples of paper_at (anti-aliased). `tones`: sRGB-encoded BGR in ink and paper
    // (what goes to the print shop); otherwise 8-bit grey, ink 0 and paper 255 (what OpenCV's
    // CharucoBoard::draw gives, for checks). Throws std::invalid_argument when the image would
    // exceed 400 megapixels.
    cv::Mat print(double dpi, bool tones) const;

private:
    GridBoardSettings settings_;
    cv::Ptr<cv::aruco::Dictionary> dictionary_;
    cv::Ptr<cv::aruco::CharucoBoard> board_;
    glm::dvec3 right_, down_, normal_;
    int bits_ = 0;                           // marker bits per side (without the one-cell ink border)
    double margin_m_ = 0.0;                  // paper between a marker and its square's edge
    double cell_m_ = 0.0;                    // side of one marker cell (bits_ + 2 cells across a marker)
    std::vector<int> square_marker_;         // per square (row-major): index into markers, -1 ink square
    std::vector<std::uint8_t> marker_bits_;  // per marker: bits_ x bits_, row-major, 1 = paper
};

}  // namespace vset::tracking
