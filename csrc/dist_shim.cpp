// pdcast's bridge to PyTorch's distributed engine (c10d): a TCPStore for the rendezvous, a Gloo
// process group (NCCL where built in and the tensors are on CUDA), and the few collectives the
// trainer needs, behind a narrow C ABI used from src/train/dist.rs. Every entry point catches
// C++ exceptions and returns them as a message: nothing here aborts the process.
#include <torch/csrc/autograd/custom_function.h>
#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#include <cstdlib>
#ifdef PDCAST_NCCL
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <chrono>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

namespace {

struct Group {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::Backend> gloo;
  c10::intrusive_ptr<c10d::Backend> nccl;  // null unless built with NCCL and asked for
  std::chrono::milliseconds timeout;
  int rank;
  int world;
};

void copy_c_string(char* err, size_t len, const std::string& msg) {
  if (err == nullptr || len == 0) return;
  size_t n = std::min(len - 1, msg.size());
  std::memcpy(err, msg.data(), n);
  err[n] = '\0';
}

// Run `f`; 0 on success, 1 with the exception's message in `err` otherwise.
template <typename F>
int guarded(char* err, size_t len, F&& f) {
  try {
    f();
    return 0;
  } catch (const std::exception& e) {
    copy_c_string(err, len, e.what());
  } catch (...) {
    copy_c_string(err, len, "unknown C++ exception");
  }
  return 1;
}

c10d::Backend& backend_for(Group& g, const at::Tensor& t) {
  if (t.is_cuda() && g.nccl) return *g.nccl;
  return *g.gloo;
}

void allreduce_sum(Group& g, at::Tensor& t) {
  std::vector<at::Tensor> v{t};
  c10d::AllreduceOptions opts;
  opts.reduceOp = c10d::ReduceOp::SUM;
  opts.timeout = g.timeout;
  backend_for(g, t).allreduce(v, opts)->wait(g.timeout);
}

// Sum over ranks that autograd differentiates: the gradient of a sum over ranks is the sum over
// ranks of the gradients (what synchronised BatchNorm's backward needs).
struct AllReduceSum : public torch::autograd::Function<AllReduceSum> {
  static at::Tensor forward(torch::autograd::AutogradContext* ctx, const at::Tensor& x,
                            int64_t group) {
    ctx->saved_data["group"] = group;
    at::Tensor y = x.detach().clone();
    allreduce_sum(*reinterpret_cast<Group*>(group), y);
    return y;
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    auto* g = reinterpret_cast<Group*>(ctx->saved_data["group"].toInt());
    at::Tensor gx = grads[0].contiguous().clone();
    allreduce_sum(*g, gx);
    return {gx, at::Tensor()};
  }
};

}  // namespace

extern "C" {

int pdc_dist_has_nccl() {
#ifdef PDCAST_NCCL
  return 1;
#else
  return 0;
#endif
}

// Rendezvous through the TCPStore at addr:port (hosted by this process when is_server), then
// create the process group(s). `prefix` namespaces the keys (a torchrun agent store is shared).
int pdc_dist_init(const char* addr, uint16_t port, int rank, int world, int64_t timeout_ms,
                  int is_server, const char* prefix, int want_nccl, void** out, char* err,
                  size_t errlen) {
  *out = nullptr;
  return guarded(err, errlen, [&] {
    auto g = std::make_unique<Group>();
    g->timeout = std::chrono::milliseconds(timeout_ms);
    g->rank = rank;
    g->world = world;
    c10d::TCPStoreOptions so;
    so.port = port;
    so.isServer = is_server != 0;
    so.numWorkers = world;
    so.waitWorkers = false;
    so.timeout = g->timeout;
    auto tcp = c10::make_intrusive<c10d::TCPStore>(std::string(addr), so);
    g->store = c10::make_intrusive<c10d::PrefixStore>(std::string(prefix), tcp);
    auto gopts = c10d::ProcessGroupGloo::Options::create_default(g->timeout);
    g->gloo = c10::make_intrusive<c10d::ProcessGroupGloo>(
        c10::make_intrusive<c10d::PrefixStore>("gloo", g->store), rank, world, gopts);
#ifdef PDCAST_NCCL
    if (want_nccl) {
      // A failed or timed-out NCCL collective must come back as an exception from wait() (the
      // Rust side turns it into the same `error:` as under Gloo), not as an abort by the
      // watchdog thread: blocking wait makes wait() throw on timeout, and async error handling
      // 2 (CleanUpOnly) aborts the communicators without killing the process, so the group's
      // destructor cannot hang on a dead peer. A user's own settings of either variable win.
      setenv("TORCH_NCCL_BLOCKING_WAIT", "1", 0);
      setenv("TORCH_NCCL_ASYNC_ERROR_HANDLING", "2", 0);
      auto nopts = c10d::ProcessGroupNCCL::Options::create();
      nopts->timeout = g->timeout;
      g->nccl = c10::make_intrusive<c10d::ProcessGroupNCCL>(
          c10::make_intrusive<c10d::PrefixStore>("nccl", g->store), rank, world, nopts);
    }
#else
    if (want_nccl) throw std::runtime_error("this pdcast was built without NCCL");
#endif
    *out = g.release();
  });
}

void pdc_dist_free(void* group) { delete reinterpret_cast<Group*>(group); }

// In place: t <- sum of t over ranks.
int pdc_dist_allreduce_sum(void* group, void* tensor, char* err, size_t errlen) {
  return guarded(err, errlen, [&] {
    allreduce_sum(*reinterpret_cast<Group*>(group), *reinterpret_cast<at::Tensor*>(tensor));
  });
}

// In place: t <- t of rank `root`.
int pdc_dist_broadcast(void* group, void* tensor, int root, char* err, size_t errlen) {
  return guarded(err, errlen, [&] {
    auto& g = *reinterpret_cast<Group*>(group);
    auto& t = *reinterpret_cast<at::Tensor*>(tensor);
    std::vector<at::Tensor> v{t};
    c10d::BroadcastOptions opts;
    opts.rootRank = root;
    opts.timeout = g.timeout;
    backend_for(g, t).broadcast(v, opts)->wait(g.timeout);
  });
}

int pdc_dist_barrier(void* group, char* err, size_t errlen) {
  return guarded(err, errlen, [&] {
    auto& g = *reinterpret_cast<Group*>(group);
    c10d::BarrierOptions opts;
    opts.timeout = g.timeout;
    g.gloo->barrier(opts)->wait(g.timeout);
  });
}

// A new tensor (owned by the caller, as torch-sys' tensors are): the differentiable sum over
// ranks of `tensor`.
int pdc_dist_allreduce_autograd(void* group, void* tensor, void** out, char* err, size_t errlen) {
  *out = nullptr;
  return guarded(err, errlen, [&] {
    at::Tensor y = AllReduceSum::apply(*reinterpret_cast<at::Tensor*>(tensor),
                                       reinterpret_cast<int64_t>(group));
    *out = new at::Tensor(std::move(y));
  });
}

int pdc_dist_store_set(void* group, const char* key, const char* value, char* err,
                       size_t errlen) {
  return guarded(err, errlen, [&] {
    std::string v(value);
    reinterpret_cast<Group*>(group)->store->set(key, std::vector<uint8_t>(v.begin(), v.end()));
  });
}

// The value of `key` into `value` (NUL-terminated, truncated to len), or found = 0 when the key
// is not set; never waits for the key.
int pdc_dist_store_try_get(void* group, const char* key, char* value, size_t len, int* found,
                           char* err, size_t errlen) {
  *found = 0;
  return guarded(err, errlen, [&] {
    auto& s = *reinterpret_cast<Group*>(group)->store;
    if (!s.check({key})) return;
    auto v = s.get(key);
    copy_c_string(value, len, std::string(v.begin(), v.end()));
    *found = 1;
  });
}

}  // extern "C"
