// The keyer of the simulated studio (config/examples/studio-sim.toml's [render.keyer]) as the
// grid tracker's matte, for tests that track the simulated camera with the talent in view.
#pragma once

#include <memory>

#include "render/keyer.hpp"

namespace vset::test_support {

inline tracking::MatteFunction studio_keyer_matte() {
    render::KeyerSettings ks;
    ks.backing = Rgb{0.06f, 0.42f, 0.09f};
    ks.gain = 1.2f;
    ks.black_clip = 0.02f;
    return render::matte_function(std::make_shared<const render::LinearKeyer>(ks));
}

}  // namespace vset::test_support
