#pragma once
/// Frame transports: a socket that carries Linux `struct can_frame` records.
///
/// FdTransport works on any such socket: a SocketCAN raw socket on the car (`can0`, `vcan0`),
/// or one end of `socketpair(AF_UNIX, SOCK_SEQPACKET)` in tests and in the simulator, which
/// keeps record boundaries as a CAN socket does. The wire layout is the kernel's 16-byte
/// can_frame in both cases, so a process cannot tell them apart. The header is free of system
/// headers; the socket calls live in transport.cpp.
#include <string>
#include <utility>

#include "ars/can/frame.hpp"

namespace ars::can {

enum class IoStatus : std::uint8_t {
  Ok,
  Timeout,    ///< nothing arrived within the timeout
  Closed,     ///< the peer closed the socket
  Malformed,  ///< a record that is not a 16-byte can_frame, or an out-of-range frame (dropped, counted by the caller)
  Error,      ///< a socket error (errno is kept in last_errno())
};
[[nodiscard]] const char* to_string(IoStatus s);

class FdTransport {
 public:
  /// Takes ownership of `fd` (closed by the destructor).
  explicit FdTransport(int fd) : fd_(fd) {}
  FdTransport(const FdTransport&) = delete;
  FdTransport& operator=(const FdTransport&) = delete;
  FdTransport(FdTransport&& o) noexcept : fd_(std::exchange(o.fd_, -1)), errno_(o.errno_) {}
  FdTransport& operator=(FdTransport&& o) noexcept;
  ~FdTransport();

  /// Sends one frame; an invalid frame (CanFrame::valid() false) is refused as Malformed.
  [[nodiscard]] IoStatus send(const CanFrame& f);
  /// Waits up to `timeout` [s] (0: poll, < 0: forever) for one frame.
  [[nodiscard]] IoStatus receive(CanFrame& f, double timeout);

  [[nodiscard]] int fd() const { return fd_; }
  [[nodiscard]] int last_errno() const { return errno_; }
  /// Gives the descriptor up without closing it.
  int release() { return std::exchange(fd_, -1); }

  /// A connected pair over socketpair(AF_UNIX, SOCK_SEQPACKET); throws std::system_error.
  [[nodiscard]] static std::pair<FdTransport, FdTransport> pair();
  /// A SocketCAN raw socket bound to `iface`; throws std::system_error naming the interface.
  [[nodiscard]] static FdTransport open_socketcan(const std::string& iface);
  /// Whether this kernel offers AF_CAN raw sockets (false in most containers).
  [[nodiscard]] static bool socketcan_available();

 private:
  int fd_ = -1;
  int errno_ = 0;
};

}  // namespace ars::can
