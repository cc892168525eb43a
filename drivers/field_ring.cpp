#include "drivers/field_ring.hpp"

#include <stdexcept>
#include <utility>

namespace vset::drivers {

FieldRing::FieldRing(int slots) {
    if (slots < 2) {
        throw std::invalid_argument("a field ring needs at least 2 slots");
    }
    for (int i = 0; i < slots; ++i) {
        slots_.push_back(std::make_unique<Slot>());
    }
}

void FieldRing::allocate(int width, int rows, bool alpha) {
    for (auto& s : slots_) {
        const std::lock_guard lock(s->m);
        s->index = -1;
        s->field.image.create(width, rows);
        if (alpha) {
            s->alpha.create(rows, width, CV_32FC1);
        }
    }
    spare_.image.create(width, rows);
    if (alpha) {
        spare_alpha_.create(rows, width, CV_32FC1);
    }
}

void FieldRing::publish(std::int64_t index) {
    Slot& s = slot(index);
    const std::lock_guard lock(s.m);
    std::swap(s.field, spare_);
    std::swap(s.alpha, spare_alpha_);
    s.index = index;
}

bool FieldRing::take(std::int64_t index, VideoField& out) {
    if (index < 0) {
        return false;
    }
    Slot& s = slot(index);
    const std::lock_guard lock(s.m);
    if (s.index != index) {
        return false;
    }
    out.index = s.field.index;
    out.parity = s.field.parity;
    out.interlaced = s.field.interlaced;
    out.capture = s.field.capture;
    s.field.image.copy_to(out.image);
    return true;
}

bool FieldRing::take_alpha(std::int64_t index, cv::Mat& out) {
    if (index < 0) {
        return false;
    }
    Slot& s = slot(index);
    const std::lock_guard lock(s.m);
    if (s.index != index || s.alpha.empty()) {
        return false;
    }
    s.alpha.copyTo(out);
    return true;
}

}  // namespace vset::drivers
