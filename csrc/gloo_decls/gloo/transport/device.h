// pdcast: gloo transport classes are only held through smart pointers by ProcessGroupGloo.
#pragma once
namespace gloo {
namespace transport {
class Device;
class UnboundBuffer;
}  // namespace transport
}  // namespace gloo
