// pdcast: gloo::Context is only held through std::shared_ptr by c10d's ProcessGroupGloo; the
// header's inline setTimeout names this member (pdcast never calls it).
#pragma once
#include <chrono>
namespace gloo {
class Context {
 public:
  void setTimeout(std::chrono::milliseconds timeout);
};
}  // namespace gloo
