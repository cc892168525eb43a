#include "render/panorama.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <numbers>
#include <stdexcept>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>
#include <glm/mat3x3.hpp>
#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/colour.hpp"
#include "core/parallel.hpp"
#include "core/simd.hpp"
#include "render/texture16.hpp"
#include "render/texture16_avx2.hpp"

namespace vset::render {

namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kTwoPi = 2.0 * std::numbers::pi;
constexpr double kDeg = kPi / 180.0;
// Rows are processed in this many bands; more bands than cores keeps the load balanced when one
// core is busy with something else.
constexpr int kBands = 16;

std::uint16_t to_u16(double v) {
    return static_cast<std::uint16_t>(std::clamp(v, 0.0, 1.0) * 65535.0 + 0.5);
}

// Copies an RGB image into the padded 4-channel texture layout (extra columns wrap, extra row clamps).
cv::Mat padded_texture(const cv::Mat& rgb16) {
    const int w = rgb16.cols;
    const int h = rgb16.rows;
    cv::Mat tex(h + 1, w + 2, CV_16UC4);
    for (int r = 0; r <= h; ++r) {
        const auto* src = rgb16.ptr<std::uint16_t>(std::min(r, h - 1));
        auto* dst = tex.ptr<std::uint16_t>(r);
        for (int c = 0; c < w + 2; ++c) {
            const int sc = c % w;
            dst[4 * c + 0] = src[3 * sc + 0];
            dst[4 * c + 1] = src[3 * sc + 1];
            dst[4 * c + 2] = src[3 * sc + 2];
            dst[4 * c + 3] = 0;
        }
    }
    return tex;
}

// The unit-rate camera rotation as a plain matrix (camera axes -> world), for the grid loop.
glm::dmat3 rotation_of(const tracking::CameraState& camera) {
    return glm::mat3_cast(glm::normalize(camera.pose.orientation));
}

}  // namespace

glm::dvec3 direction_of(double lon, double lat) {
    return {std::cos(lat) * std::sin(lon), std::cos(lat) * std::cos(lon), std::sin(lat)};
}

Panorama::Panorama(const cv::Mat& linear_rgb, int map_step) {
    if (linear_rgb.empty() || linear_rgb.cols < 8 || linear_rgb.rows < 4) {
        throw std::invalid_argument("panorama: texture must be at least 8 x 4 pixels");
    }
    const cv::Mat rgb16 = linear_rgb16_of(linear_rgb, "panorama: texture");
    width_ = rgb16.cols;
    height_ = rgb16.rows;
    texture_ = padded_texture(rgb16);
    set_map_step(map_step);
}

cv::Mat linear_rgb16_of(const cv::Mat& linear_rgb, const char* what) {
    if (linear_rgb.type() == CV_16UC3) {
        return linear_rgb;
    }
    if (linear_rgb.type() == CV_32FC3) {
        cv::Mat rgb16;
        linear_rgb.convertTo(rgb16, CV_16UC3, 65535.0);  // saturates to [0, 65535]
        return rgb16;
    }
    throw std::invalid_argument(std::string(what) + " must be CV_16UC3 or CV_32FC3 linear RGB");
}

cv::Mat read_image_bgr8(const std::string& path, const char* who) {
    // Checked first so a missing file is our error, not an OpenCV log line.
    if (!std::filesystem::is_regular_file(path)) {
        throw std::runtime_error(std::string(who) + ": no image file '" + path + "'");
    }
    cv::Mat bgr = cv::imread(path, cv::IMREAD_COLOR);
    if (bgr.empty()) {
        throw std::runtime_error(std::string(who) + ": cannot read image '" + path + "'");
    }
    return bgr;
}

cv::Mat linear_rgb16_from_bgr8(const cv::Mat& bgr, Transfer transfer) {
    std::array<std::uint16_t, 256> lut{};
    for (int i = 0; i < 256; ++i) {
        const double s = i / 255.0;
        double lin = 0.0;
        if (transfer == Transfer::srgb) {
            lin = s <= 0.04045 ? s / 12.92 : std::pow((s + 0.055) / 1.055, 2.4);
        } else {
            lin = inverse_oetf_709(static_cast<float>(s));
        }
        lut[static_cast<std::size_t>(i)] = to_u16(lin);
    }
    cv::Mat rgb16(bgr.rows, bgr.cols, CV_16UC3);
    for (int r = 0; r < bgr.rows; ++r) {
        const auto* src = bgr.ptr<std::uint8_t>(r);
        auto* dst = rgb16.ptr<std::uint16_t>(r);
        for (int c = 0; c < bgr.cols; ++c) {
            dst[3 * c + 0] = lut[src[3 * c + 2]];
            dst[3 * c + 1] = lut[src[3 * c + 1]];
            dst[3 * c + 2] = lut[src[3 * c + 0]];
        }
    }
    return rgb16;
}

Panorama Panorama::from_file(const std::string& path, Transfer transfer, int map_step) {
    const cv::Mat bgr = read_image_bgr8(path, "panorama");
    if (std::abs(bgr.cols - 2 * bgr.rows) > std::max(2, bgr.cols / 100)) {
        throw std::runtime_error("panorama: image '" + path + "' is " + std::to_string(bgr.cols) + " x " +
                                 std::to_string(bgr.rows) + ", an equirectangular panorama must be 2:1");
    }
    return Panorama(linear_rgb16_from_bgr8(bgr, transfer), map_step);
}

void Panorama::set_map_step(int step) {
    if (step < 1 || step > 64) {
        throw std::invalid_argument("panorama: map_step must be in 1..64");
    }
    map_step_ = step;
}

glm::dvec2 Panorama::texel_of(const glm::dvec3& d) const {
    const double lon = std::atan2(d.x, d.y);
    const double lat = std::atan2(d.z, std::hypot(d.x, d.y));
    const double x = (lon / kTwoPi + 0.5) * width_ - 0.5;
    const double y = std::clamp((0.5 - lat / kPi) * height_ - 0.5, 0.0, height_ - 1.0);
    return {x, y};
}

glm::dvec3 Panorama::sample(double x, double y) const {
    x -= width_ * std::floor(x / width_);
    y = std::clamp(y, 0.0, height_ - 1.0);
    const int ix = std::min(static_cast<int>(x), width_ - 1);
    const int iy = static_cast<int>(y);
    const double fx = x - ix;
    const double fy = y - iy;
    const auto* p0 = texture_.ptr<std::uint16_t>(iy) + 4 * ix;
    const auto* p1 = texture_.ptr<std::uint16_t>(iy + 1) + 4 * ix;
    glm::dvec3 out;
    for (int k = 0; k < 3; ++k) {
        const double top = p0[k] + fx * (p0[k + 4] - p0[k]);
        const double bot = p1[k] + fx * (p1[k + 4] - p1[k]);
        out[k] = (top + fy * (bot - top)) / 65535.0;
    }
    return out;
}

void Panorama::build_grid(const tracking::CameraState& camera, const VideoFormat& format, int parity, int step) {
    const FieldLens l = field_lens(camera, format, parity, "panorama render");
    const glm::dmat3 rot = rotation_of(camera);
    // Nodes every `step` pixels, the last one at or past the last pixel centre.
    grid_cols_ = (l.width - 1 + step - 1) / step + 1;
    grid_rows_ = (l.rows - 1 + step - 1) / step + 1;
    grid_step_ = step;
    field_width_ = l.width;
    field_rows_ = l.rows;
    const std::size_t n = static_cast<std::size_t>(grid_cols_) * static_cast<std::size_t>(grid_rows_);
    if (grid_x_.size() != n) {
        grid_x_.resize(n);
        grid_y_.resize(n);
    }
    const double w = width_;
    const double h = height_;
    prepare_grid_nodes(l, camera.hfov, step, grid_cols_, grid_rows_);
    vset::parallel_for(cv::Range(0, grid_rows_), [&](const cv::Range& range) {
        for (int i = range.start; i < range.end; ++i) {
            float* gx = grid_x_.data() + static_cast<std::size_t>(i) * grid_cols_;
            float* gy = grid_y_.data() + static_cast<std::size_t>(i) * grid_cols_;
            for (int j = 0; j < grid_cols_; ++j) {
                const glm::dvec2 c = grid_node(l, step, i, j);
                // rot * (cx, 1, cz); the direction needs no normalising for atan2.
                const glm::dvec3 d = rot[0] * c.x + rot[1] + rot[2] * c.y;
                const double lon = std::atan2(d.x, d.y);
                const double lat = std::atan2(d.z, std::hypot(d.x, d.y));
                gx[j] = static_cast<float>((lon / kTwoPi + 0.5) * w - 0.5);
                gy[j] = static_cast<float>(std::clamp((0.5 - lat / kPi) * h - 0.5, 0.0, h - 1.0));
            }
        }
    });
}

void Panorama::lookup_row(int row, float* xs, float* ys) const {
    std::vector<float> nodes(node_floats());
    node_line(row, nodes.data());
    columns_from_nodes(nodes.data(), 0, 1, field_width_, xs, ys);
}

std::size_t Panorama::node_floats() const {
    return 4 * static_cast<std::size_t>(grid_cols_);
}

void Panorama::node_line(int row, float* __restrict nodes) const {
    const int step = grid_step_;
    const int cols = grid_cols_;
    const float w = static_cast<float>(width_);
    const cv::v_float32x4 vw = cv::v_setall_f32(w);
    const cv::v_float32x4 vhalf = cv::v_setall_f32(0.5f * w);
    // v moved by a whole turn to lie within half a turn of ref.
    const auto unwrap = [&](cv::v_float32x4 v, cv::v_float32x4 ref) __attribute__((always_inline)) {
        const cv::v_float32x4 d = v - ref;
        return v - (vw & (d > vhalf)) + (vw & (cv::v_setzero_f32() - d > vhalf));
    };
    // This row's node line: the two grid rows around it blended (the bottom unwrapped against the
    // top), then each cell's slope toward its right node unwrapped against its left one, so no
    // interpolation spans the seam. The last node has none: past it the last value holds.
    const GridRows around = grid_rows_around(row, step, grid_rows_);
    const float* tx = grid_x_.data() + static_cast<std::size_t>(around.top) * cols;
    const float* ty = grid_y_.data() + static_cast<std::size_t>(around.top) * cols;
    const float* bx = grid_x_.data() + static_cast<std::size_t>(around.bottom) * cols;
    const float* by = grid_y_.data() + static_cast<std::size_t>(around.bottom) * cols;
    float* nx = nodes;
    float* ny = nodes + cols;
    float* sx = nodes + 2 * static_cast<std::size_t>(cols);
    float* sy = nodes + 3 * static_cast<std::size_t>(cols);
    const cv::v_float32x4 vfy = cv::v_setall_f32(around.weight);
    int j = 0;
    for (; j + 4 <= cols; j += 4) {
        const cv::v_float32x4 t = cv::v_load(tx + j);
        const cv::v_float32x4 ty4 = cv::v_load(ty + j);
        cv::v_store(nx + j, cv::v_fma(vfy, unwrap(cv::v_load(bx + j), t) - t, t));
        cv::v_store(ny + j, cv::v_fma(vfy, cv::v_load(by + j) - ty4, ty4));
    }
    for (; j < cols; ++j) {
        const float b = bx[j] - tx[j] > 0.5f * w ? bx[j] - w : (tx[j] - bx[j] > 0.5f * w ? bx[j] + w : bx[j]);
        nx[j] = tx[j] + around.weight * (b - tx[j]);
        ny[j] = ty[j] + around.weight * (by[j] - ty[j]);
    }
    const float inv_step = 1.f / static_cast<float>(step);
    const cv::v_float32x4 vinv = cv::v_setall_f32(inv_step);
    j = 0;
    for (; j + 5 <= cols; j += 4) {
        const cv::v_float32x4 l = cv::v_load(nx + j);
        cv::v_store(sx + j, (unwrap(cv::v_load(nx + j + 1), l) - l) * vinv);
        cv::v_store(sy + j, (cv::v_load(ny + j + 1) - cv::v_load(ny + j)) * vinv);
    }
    for (; j + 1 < cols; ++j) {
        const float r =
            nx[j + 1] - nx[j] > 0.5f * w ? nx[j + 1] - w : (nx[j] - nx[j + 1] > 0.5f * w ? nx[j + 1] + w : nx[j + 1]);
        sx[j] = (r - nx[j]) * inv_step;
        sy[j] = (ny[j + 1] - ny[j]) * inv_step;
    }
    sx[cols - 1] = 0.f;
    sy[cols - 1] = 0.f;
}

void Panorama::columns_from_nodes(const float* __restrict nodes, int first, int stride, int count, float* __restrict xs,
                                  float* __restrict ys) const {
    const int step = grid_step_;
    const int cols = grid_cols_;
    const float w = static_cast<float>(width_);
    const cv::v_float32x4 vw = cv::v_setall_f32(w);
    const cv::v_float32x4 vzero = cv::v_setzero_f32();
    const auto wrap = [&](cv::v_float32x4 x) __attribute__((always_inline)) {
        return x + (vw & (x < vzero)) - (vw & (x >= vw));
    };
    const float* nx = nodes;
    const float* ny = nodes + cols;
    const float* sx = nodes + 2 * static_cast<std::size_t>(cols);
    const float* sy = nodes + 3 * static_cast<std::size_t>(cols);
    // Sample s is column first + s * stride, in cell j at offset k: node + slope * k, x wrapped.
    int j = 0;
    int s = 0;
    const int per_cell = step % stride == 0 ? step / stride : 0;
    if (first == 0 && per_cell % 4 == 0 && per_cell > 0 && per_cell <= 64) {
        // Whole cells, four samples a vector (the usual grids: map_step 4 to 64, stride 1 or 2).
        cv::v_float32x4 offsets[16];
        for (int q = 0; q < per_cell / 4; ++q) {
            offsets[q] = cv::v_float32x4(0.f, 1.f, 2.f, 3.f) * cv::v_setall_f32(static_cast<float>(stride)) +
                         cv::v_setall_f32(static_cast<float>(4 * q * stride));
        }
        const int whole = std::min(count / per_cell, cols);
        for (j = 0; j < whole; ++j, s += per_cell) {
            const cv::v_float32x4 xl = cv::v_setall_f32(nx[j]);
            const cv::v_float32x4 yl = cv::v_setall_f32(ny[j]);
            const cv::v_float32x4 dx = cv::v_setall_f32(sx[j]);
            const cv::v_float32x4 dy = cv::v_setall_f32(sy[j]);
            for (int q = 0; q < per_cell / 4; ++q) {
                cv::v_store(xs + s + 4 * q, wrap(cv::v_fma(offsets[q], dx, xl)));
                cv::v_store(ys + s + 4 * q, cv::v_fma(offsets[q], dy, yl));
            }
        }
    }
    // The rest one by one (the last partial cell, other strides, a start inside a cell).
    for (; s < count; ++s) {
        const int col = first + s * stride;
        j = std::min(col / step, cols - 1);
        const float k = static_cast<float>(col - j * step);
        float x = nx[j] + sx[j] * k;
        x = x < 0.f ? x + w : (x >= w ? x - w : x);
        xs[s] = x;
        ys[s] = ny[j] + sy[j] * k;
    }
}

void Panorama::prepare(const tracking::CameraState& camera, const VideoFormat& format, int parity) {
    build_grid(camera, format, parity, map_step_);
}

namespace {

// Samples of the even columns (and, for an even width, the last column after them) to a row:
// each odd column the mean of its two neighbours, the last column its own sample.
void widen_pairs(const float* __restrict h, int width, float* __restrict out) {
    const int even = (width + 1) / 2;
    int i = 0;
    const cv::v_float32x4 half = cv::v_setall_f32(0.5f);
    for (; i + 4 < even; i += 4) {  // odd columns 2i+1 .. 2i+7 lie between even samples
        const cv::v_float32x4 a = cv::v_load(h + i);
        const cv::v_float32x4 mid = (a + cv::v_load(h + i + 1)) * half;
        cv::v_float32x4 lo;
        cv::v_float32x4 hi;
        cv::v_zip(a, mid, lo, hi);
        cv::v_store(out + 2 * i, lo);
        cv::v_store(out + 2 * i + 4, hi);
    }
    for (; i < even; ++i) {
        out[2 * i] = h[i];
        if (2 * i + 1 < width) {
            out[2 * i + 1] = 2 * i + 1 == width - 1 ? h[even] : 0.5f * (h[i] + h[i + 1]);
        }
    }
}

}  // namespace

void Panorama::render_row(int row, float* __restrict r, float* __restrict g, float* __restrict b,
                          float* scratch) const {
    const int width = field_width_;
    // Scratch: the row's node line, then the sampled columns' coordinates, then their colour.
    float* nodes = scratch;
    float* coords = scratch + 4 * (static_cast<std::size_t>(width) + 1);
    node_line(row, nodes);
    if (column_step_ == 1) {
        sample_columns(nodes, 0, 1, width, coords, r, g, b);
        return;
    }
    // Every other column sampled, the last one always, and the columns between them the mean of
    // their neighbours: exact where both fall in one texel cell (a magnified texture).
    const int even = (width + 1) / 2;
    const int n = even + (width % 2 == 0 ? 1 : 0);
    float* hr = coords + 2 * static_cast<std::size_t>(n);
    float* hg = hr + n;
    float* hb = hg + n;
    sample_columns(nodes, 0, 2, even, coords, hr, hg, hb);
    if (n > even) {
        sample_columns(nodes, width - 1, 1, 1, coords, hr + even, hg + even, hb + even);
    }
    widen_pairs(hr, width, r);
    widen_pairs(hg, width, g);
    widen_pairs(hb, width, b);
}

void Panorama::sample_columns(const float* nodes, int first, int stride, int count, float* coords, float* r, float* g,
                              float* b) const {
    float* __restrict xs = coords;
    float* __restrict ys = coords + count;
    columns_from_nodes(nodes, first, stride, count, xs, ys);
    const std::size_t tex_step = texture_.step1();
    const std::uint16_t* __restrict tex = texture_.ptr<std::uint16_t>(0);
    int done = 0;
#if defined(VSET_AVX2_KERNELS)
    if (simd::avx2()) {
        done = avx2::bilinear_rgba16_row(tex, tex_step, xs, ys, count, r, g, b);
    }
#endif
    const auto pixel = [&](int c) __attribute__((always_inline)) {
        return bilinear_rgba16(tex, tex_step, xs[c], ys[c]);
    };
    store_planar_row(count, pixel, r, g, b, done);
}

void Panorama::set_column_step(int step) {
    if (step != 1 && step != 2) {
        throw std::invalid_argument("panorama: column_step must be 1 or 2");
    }
    column_step_ = step;
}

void Panorama::render(const tracking::CameraState& camera, const VideoFormat& format, int parity, cv::Mat& out) {
    prepare(camera, format, parity);
    const int width = field_width_;
    const int rows = field_rows_;
    out.create(rows, width, CV_32FC3);
    const auto w = static_cast<std::size_t>(width);
    const std::size_t per_band = scratch_floats(width) + 3 * w;
    if (band_scratch_.size() < per_band * kBands) {
        band_scratch_.resize(per_band * kBands);
    }
    vset::parallel_for(cv::Range(0, kBands), [&](const cv::Range& bands) {
        for (int band = bands.start; band < bands.end; ++band) {
            float* s = band_scratch_.data() + per_band * static_cast<std::size_t>(band);
            float* pr = s + scratch_floats(width);
            float* pg = pr + w;
            float* pb = pg + w;
            for (int r = rows * band / kBands; r < rows * (band + 1) / kBands; ++r) {
                render_row(r, pr, pg, pb, s);
                float* o = out.ptr<float>(r);
                int c = 0;
                for (; c + 4 <= width; c += 4) {
                    cv::v_store_interleave(o + 3 * c, cv::v_load(pr + c), cv::v_load(pg + c), cv::v_load(pb + c));
                }
                for (; c < width; ++c) {
                    o[3 * c + 0] = pr[c];
                    o[3 * c + 1] = pg[c];
                    o[3 * c + 2] = pb[c];
                }
            }
        }
    });
}

void Panorama::render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity, cv::Mat& out) {
    render_background_planar(*this, camera, format, parity, out, band_scratch_);
}

LookupError measure_lookup_error(Panorama& p, const tracking::CameraState& camera, const VideoFormat& format,
                                 int parity, int map_step, const cv::Mat* exact_x, const cv::Mat* exact_y) {
    if (map_step < 1 || map_step > 64) {
        throw std::invalid_argument("measure_lookup_error: map_step must be in 1..64");
    }
    const FieldLens l = field_lens(camera, format, parity, "panorama render");
    const bool exact = exact_x != nullptr && exact_y != nullptr;
    if (exact && (exact_x->size() != cv::Size(l.width, l.rows) || exact_y->size() != exact_x->size() ||
                  exact_x->type() != CV_32FC1 || exact_y->type() != CV_32FC1)) {
        throw std::invalid_argument("measure_lookup_error: the exact maps must be CV_32FC1 field rasters");
    }
    p.build_grid(camera, format, parity, map_step);
    std::vector<float> xs(static_cast<std::size_t>(l.width));
    std::vector<float> ys(static_cast<std::size_t>(l.width));
    const glm::dquat q = glm::normalize(camera.pose.orientation);
    double max_err = 0.0;
    double sum_sq = 0.0;
    std::size_t count = 0;
    for (int r = 0; r < l.rows; ++r) {
        p.lookup_row(r, xs.data(), ys.data());
        const double v = l.frame_v(r);
        for (int c = 0; c < l.width; ++c) {
            const double lon = ((xs[static_cast<std::size_t>(c)] + 0.5) / p.width_ - 0.5) * kTwoPi;
            const double lat = (0.5 - (ys[static_cast<std::size_t>(c)] + 0.5) / p.height_) * kPi;
            const auto uv = tracking::project_direction(l.k, q, direction_of(lon, lat));
            double want_u = c + 0.5, want_v = v;
            if (exact) {
                want_u = exact_x->at<float>(r, c) + 0.5;
                want_v = l.frame_v(exact_y->at<float>(r, c));
            }
            // A lookup behind the camera is as wrong as it gets: count it as a raster diagonal.
            const double err = uv ? std::hypot(uv->x - want_u, uv->y - want_v)
                                  : std::hypot(static_cast<double>(format.width), static_cast<double>(format.height));
            max_err = std::max(max_err, err);
            sum_sq += err * err;
            ++count;
        }
    }
    return {max_err, std::sqrt(sum_sq / static_cast<double>(count))};
}

// ---------------------------------------------------------------------------------------------
// The built-in studio.

namespace {

struct Rgbd {
    double r, g, b;
};

Rgbd mix(const Rgbd& a, const Rgbd& b, double t) {
    return {a.r + t * (b.r - a.r), a.g + t * (b.g - a.g), a.b + t * (b.b - a.b)};
}
Rgbd scale(const Rgbd& a, double s) {
    return {a.r * s, a.g * s, a.b * s};
}
double clamp01(double v) {
    return std::clamp(v, 0.0, 1.0);
}
// Coverage of a band |d| < half_width by a texel of footprint `fw` (box-filtered edge).
double band_coverage(double d, double half_width, double fw) {
    fw = std::max(fw, 1e-9);
    return clamp01(0.5 + (half_width - std::abs(d)) / fw) * std::min(1.0, 2.0 * half_width / fw);
}

constexpr double kWallTop = 40.0 * kDeg;   // walls up to here, ceiling above
constexpr double kSkirting = -1.2 * kDeg;  // horizon strip between this and 0
constexpr double kCameraHeight = 1.6;      // metres above the floor, for the floor grid
constexpr int kPanels = 18;                // 20-degree wall panels

const std::array<Rgbd, 6> kPalette = {{
    {0.10, 0.15, 0.32},  // blue
    {0.05, 0.20, 0.22},  // teal
    {0.34, 0.15, 0.05},  // warm orange
    {0.17, 0.08, 0.25},  // purple
    {0.19, 0.19, 0.20},  // grey
    {0.30, 0.25, 0.10},  // ochre
}};

// Linear colour of the studio (without markers) in direction (lon, lat); `ta` is a texel's angle.
Rgbd studio(double lon, double lat, double ta) {
    if (lat > kWallTop) {
        // Dim ceiling with a ring of soft lights.
        const double t = (lat - kWallTop) / (0.5 * kPi - kWallTop);
        Rgbd c = mix({0.05, 0.05, 0.06}, {0.015, 0.015, 0.02}, t);
        const double ring = std::exp(-std::pow((lat - 62.0 * kDeg) / (2.5 * kDeg), 2));
        const double az = std::cos(8.0 * lon);  // 8 lights around
        const double light = ring * std::pow(std::max(0.0, az), 60.0 * std::cos(lat) + 1.0);
        c.r += 0.9 * light;
        c.g += 0.88 * light;
        c.b += 0.8 * light;
        return c;
    }
    if (lat >= 0.0) {
        const double panel_width = kTwoPi / kPanels;
        const double pos = (lon + kPi) / panel_width;
        const int index = static_cast<int>(std::floor(pos)) % kPanels;
        const double u = pos - std::floor(pos);  // 0..1 across the panel
        Rgbd c = kPalette[static_cast<std::size_t>(index) % kPalette.size()];
        // Soft wash of light: brightest at eye height, falling toward the top and the sides.
        const double wash = 0.55 + 0.6 * std::exp(-std::pow((lat - 12.0 * kDeg) / (14.0 * kDeg), 2));
        c = scale(c, wash * (0.8 + 0.2 * std::sin(kPi * u)));
        // Dark seams between panels (0.3 degree wide), box-filtered by the texel's width.
        const double seam_d = std::min(u, 1.0 - u) * panel_width * std::cos(lat);
        c = mix(c, {0.01, 0.01, 0.01}, band_coverage(seam_d, 0.15 * kDeg, ta * std::cos(lat)));
        // A cyan light strip near the top of the walls.
        c = mix(c, {0.25, 0.75, 0.85}, band_coverage(lat - 33.0 * kDeg, 0.4 * kDeg, ta));
        return c;
    }
    if (lat >= kSkirting) {
        return {0.03, 0.03, 0.035};
    }
    // Floor: a plane kCameraHeight below the eye with a 1 m grid, lit in a pool near the centre.
    const double down = -std::sin(lat);
    const double t = kCameraHeight * std::cos(lat) / down;  // horizontal distance to the floor point
    const double px = t * std::sin(lon);
    const double py = t * std::cos(lon);
    Rgbd c = scale({0.13, 0.12, 0.11}, 0.35 + 0.65 * std::exp(-t * t / 60.0));
    // A texel's footprint on the floor: across (t * ta) and along the view (dt/dlat * ta).
    const double fw = std::max(t * ta, kCameraHeight / (down * down) * ta);
    const double line =
        std::max(band_coverage(px - std::round(px), 0.015, fw), band_coverage(py - std::round(py), 0.015, fw));
    const double fade = std::exp(-t / 25.0);
    return mix(c, {0.38, 0.37, 0.34}, line * fade);
}

struct MarkerSpec {
    double lon_deg;
    double lat_deg;
};

// Three rings of twelve in the band the cameras usually see, offset so no two share a
// longitude, plus a few high and low ones so steep tilts still see some.
std::vector<MarkerSpec> marker_specs() {
    std::vector<MarkerSpec> m;
    const std::array<double, 3> ring_lat = {-15.0, 5.0, 25.0};
    const std::array<double, 3> ring_offset = {0.0, 10.0, 20.0};
    for (std::size_t ring = 0; ring < ring_lat.size(); ++ring) {
        for (int k = 0; k < 12; ++k) {
            double lon = ring_offset[ring] + 30.0 * k;
            if (lon > 180.0) {
                lon -= 360.0;
            }
            m.push_back({lon, ring_lat[ring]});
        }
    }
    for (double lon : {45.0, 135.0, -45.0, -135.0}) {
        m.push_back({lon, 70.0});
    }
    for (double lon : {0.0, 120.0, -120.0}) {
        m.push_back({lon, -55.0});
    }
    return m;
}

// Draws one marker: a near-black tangent-plane square with a Gaussian blob in its centre.
void draw_marker(cv::Mat& rgb16, const glm::dvec3& m, double sigma) {
    const int w = rgb16.cols;
    const int h = rgb16.rows;
    const double lon_m = std::atan2(m.x, m.y);
    const double lat_m = std::asin(std::clamp(m.z, -1.0, 1.0));
    const glm::dvec3 east(std::cos(lon_m), -std::sin(lon_m), 0.0);
    const glm::dvec3 north = glm::cross(east, m);
    const double half = std::tan(kMarkerPatchHalfAngle);
    // Bounding box in texels, generous enough for the square's corners.
    const double reach = kMarkerPatchHalfAngle * 1.5;
    const double lat_hi = std::min(0.5 * kPi, lat_m + reach);
    const double lat_lo = std::max(-0.5 * kPi, lat_m - reach);
    const double widest = std::max(std::cos(std::max(std::abs(lat_hi), std::abs(lat_lo))), 0.05);
    const double lon_reach = std::min(kPi, reach / widest);
    const int j0 = std::max(0, static_cast<int>(std::floor((0.5 - lat_hi / kPi) * h)));
    const int j1 = std::min(h - 1, static_cast<int>(std::ceil((0.5 - lat_lo / kPi) * h)));
    const int i0 = static_cast<int>(std::floor(((lon_m - lon_reach) / kTwoPi + 0.5) * w));
    const int i1 = static_cast<int>(std::ceil(((lon_m + lon_reach) / kTwoPi + 0.5) * w));
    const std::uint16_t patch = to_u16(kMarkerPatchLevel);
    for (int j = j0; j <= j1; ++j) {
        const double lat = (0.5 - (j + 0.5) / h) * kPi;
        auto* row = rgb16.ptr<std::uint16_t>(j);
        for (int i = i0; i <= i1; ++i) {
            const int wi = ((i % w) + w) % w;  // wraps across the seam
            const double lon = ((wi + 0.5) / w - 0.5) * kTwoPi;
            const glm::dvec3 d = direction_of(lon, lat);
            const double along = glm::dot(d, m);
            if (along <= 0.0) {
                continue;
            }
            const double a = glm::dot(d, east) / along;
            const double b = glm::dot(d, north) / along;
            if (std::abs(a) > half || std::abs(b) > half) {
                continue;
            }
            const double theta = std::atan(std::hypot(a, b));
            const double blob = std::exp(-0.5 * theta * theta / (sigma * sigma));
            const std::uint16_t v = std::max(patch, to_u16(kMarkerPatchLevel + (1.0 - kMarkerPatchLevel) * blob));
            row[3 * wi + 0] = v;
            row[3 * wi + 1] = v;
            row[3 * wi + 2] = v;
        }
    }
}

}  // namespace

double builtin_marker_sigma(int width) {
    return std::max(0.1 * kDeg, kTwoPi / std::max(width, 1));
}

std::vector<glm::dvec3> builtin_markers() {
    std::vector<glm::dvec3> out;
    for (const MarkerSpec& s : marker_specs()) {
        out.push_back(direction_of(s.lon_deg * kDeg, s.lat_deg * kDeg));
    }
    return out;
}

Panorama make_builtin_panorama(int width, int map_step) {
    if (width < 1024 || width > 16384 || width % 2 != 0) {
        throw std::invalid_argument("built-in panorama: width must be even and in 1024..16384");
    }
    const int height = width / 2;
    cv::Mat rgb16(height, width, CV_16UC3);
    const double ta = kTwoPi / width;
    vset::parallel_for(cv::Range(0, height), [&](const cv::Range& range) {
        for (int j = range.start; j < range.end; ++j) {
            const double lat = (0.5 - (j + 0.5) / height) * kPi;
            auto* row = rgb16.ptr<std::uint16_t>(j);
            for (int i = 0; i < width; ++i) {
                const double lon = ((i + 0.5) / width - 0.5) * kTwoPi;
                const Rgbd c = studio(lon, lat, ta);
                row[3 * i + 0] = to_u16(c.r);
                row[3 * i + 1] = to_u16(c.g);
                row[3 * i + 2] = to_u16(c.b);
            }
        }
    });
    const double sigma = builtin_marker_sigma(width);
    for (const glm::dvec3& m : builtin_markers()) {
        draw_marker(rgb16, m, sigma);
    }
    return Panorama(rgb16, map_step);
}

}  // namespace vset::render
