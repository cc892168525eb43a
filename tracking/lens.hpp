// Lens model: raw zoom (and focus) encoder counts to field of view (and focus distance).
#pragma once

#include <vector>

namespace vset::config {
class Table;
}

namespace vset::tracking {

// A monotonic table over encoder counts, interpolated linearly between entries and clamped at
// the ends (clamping is reported, never silent).
class LensTable {
public:
    LensTable() = default;
    // zoom_counts strictly increasing; hfov_rad strictly monotonic (either direction) and in (0, pi).
    // Throws std::invalid_argument otherwise.
    LensTable(std::vector<double> zoom_counts, std::vector<double> hfov_rad);

    // Horizontal field of view for a zoom count; `clamped` is set when the count is outside the table.
    double hfov_for_zoom(double zoom_counts, bool* clamped = nullptr) const;
    // The inverse, for the simulator: the zoom count that gives this field of view.
    double zoom_for_hfov(double hfov_rad, bool* clamped = nullptr) const;
    bool empty() const { return zoom_.empty(); }

private:
    std::vector<double> zoom_;
    std::vector<double> hfov_;
};

// Reads a lens table from config: `zoom = [counts...]`, `hfov_deg = [degrees...]` of equal
// length (at least 2). Throws config::ConfigError located at the offending key.
LensTable lens_table_from(config::Table& t);

}  // namespace vset::tracking
