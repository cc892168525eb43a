// The protocols vset-decode knows, one per tools/decode_<protocol>.cpp; the table is in
// vset_decode_main.cpp.
#pragma once

#include "tools/decode_common.hpp"

namespace vset::decode {

extern const Protocol kFreedProtocol;
extern const Protocol kHidProtocol;

}  // namespace vset::decode
