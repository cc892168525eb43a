// The protocols vset-decode knows, one per tools/decode_<protocol>.cpp; the table is in
// vset_decode_main.cpp.
#pragma once

#include "tools/decode_common.hpp"

namespace vset::decode {

extern const Protocol kFlockProtocol;
extern const Protocol kFreedProtocol;
extern const Protocol kSlcanProtocol;  // and kCandumpProtocol: tools/decode_slcan.cpp
extern const Protocol kCandumpProtocol;
extern const Protocol kHidProtocol;
extern const Protocol kModbusProtocol;
extern const Protocol kOpenTrackioProtocol;

}  // namespace vset::decode
