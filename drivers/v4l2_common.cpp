#include "drivers/v4l2_common.hpp"

#include <linux/videodev2.h>

namespace vset::drivers {

std::string fourcc(std::uint32_t f) {
    std::string s;
    for (int i = 0; i < 4; ++i) {
        s += static_cast<char>((f >> (8 * i)) & 0xff);
    }
    return s;
}

std::string v4l2_field_name(std::uint32_t field) {
    switch (field) {
        case V4L2_FIELD_ANY:
            return "ANY";
        case V4L2_FIELD_NONE:
            return "NONE";
        case V4L2_FIELD_TOP:
            return "TOP";
        case V4L2_FIELD_BOTTOM:
            return "BOTTOM";
        case V4L2_FIELD_INTERLACED:
            return "INTERLACED";
        case V4L2_FIELD_SEQ_TB:
            return "SEQ_TB";
        case V4L2_FIELD_SEQ_BT:
            return "SEQ_BT";
        case V4L2_FIELD_ALTERNATE:
            return "ALTERNATE";
        case V4L2_FIELD_INTERLACED_TB:
            return "INTERLACED_TB";
        case V4L2_FIELD_INTERLACED_BT:
            return "INTERLACED_BT";
        default:
            return std::to_string(field);
    }
}

}  // namespace vset::drivers
