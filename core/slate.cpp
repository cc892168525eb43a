#include "core/slate.hpp"

#include <array>
#include <cmath>

#include "core/colour.hpp"

namespace vset {

void colour_bars_75(Matrix matrix, int width, int height, Image422& out) {
    out.create(width, height);
    constexpr float a = 0.75f;
    static constexpr std::array<Rgb, 8> bars{{{a, a, a},
                                              {a, a, 0.f},
                                              {0.f, a, a},
                                              {0.f, a, 0.f},
                                              {a, 0.f, a},
                                              {a, 0.f, 0.f},
                                              {0.f, 0.f, a},
                                              {0.f, 0.f, 0.f}}};
    const int pairs = width / 2;
    for (int i = 0; i < 8; ++i) {
        // In pixel pairs, so a chroma sample never straddles two bars.
        const int x0 = 2 * (pairs * i / 8);
        const int x1 = 2 * (pairs * (i + 1) / 8);
        if (x1 <= x0) {
            continue;
        }
        std::uint8_t y = 16;
        float cb = 128.f;
        float cr = 128.f;
        encode_ycbcr(matrix, bars[static_cast<std::size_t>(i)], y, cb, cr);
        out.y.colRange(x0, x1).setTo(y);
        out.cb.colRange(x0 / 2, x1 / 2).setTo(static_cast<int>(std::lround(cb)));
        out.cr.colRange(x0 / 2, x1 / 2).setTo(static_cast<int>(std::lround(cr)));
    }
}

void slate_field(const VideoFormat& format, Image422& out) {
    colour_bars_75(format.matrix, format.width, format.field_height(), out);
}

}  // namespace vset
