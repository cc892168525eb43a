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

void reset_capture_crop(int fd) {
    v4l2_selection crop{};
    crop.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    crop.target = V4L2_SEL_TGT_CROP_DEFAULT;
    if (xioctl(fd, VIDIOC_G_SELECTION, &crop) == 0) {
        crop.target = V4L2_SEL_TGT_CROP;
        static_cast<void>(xioctl(fd, VIDIOC_S_SELECTION, &crop));
    }
}

std::string compose_whole_buffer(int fd, std::uint32_t width, std::uint32_t height) {
    const v4l2_rect full{0, 0, width, height};
    v4l2_selection c{};
    c.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    c.target = V4L2_SEL_TGT_COMPOSE;
    if (xioctl(fd, VIDIOC_G_SELECTION, &c) < 0) {
        return {};  // no composing: the picture is the buffer
    }
    const auto is_full = [&](const v4l2_rect& r) {
        return r.left == 0 && r.top == 0 && r.width == full.width && r.height == full.height;
    };
    if (is_full(c.r)) {
        return {};
    }
    c.r = full;
    if (xioctl(fd, VIDIOC_S_SELECTION, &c) < 0 || !is_full(c.r)) {
        return "composes the picture into " + std::to_string(c.r.width) + "x" + std::to_string(c.r.height) + " at " +
               std::to_string(c.r.left) + "," + std::to_string(c.r.top) + " of the " + std::to_string(full.width) +
               "x" + std::to_string(full.height) + " buffer and will not fill it";
    }
    return {};
}

}  // namespace vset::drivers
