#include "ars/can/transport.hpp"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <system_error>

#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

namespace ars::can {

static_assert(sizeof(can_frame) == 16, "the kernel's classic can_frame is 16 bytes");

const char* to_string(IoStatus s) {
  switch (s) {
    case IoStatus::Ok: return "ok";
    case IoStatus::Timeout: return "timeout";
    case IoStatus::Closed: return "closed";
    case IoStatus::Malformed: return "malformed";
    case IoStatus::Error: return "error";
  }
  return "?";
}

FdTransport& FdTransport::operator=(FdTransport&& o) noexcept {
  if (this != &o) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = std::exchange(o.fd_, -1);
    errno_ = o.errno_;
  }
  return *this;
}

FdTransport::~FdTransport() {
  if (fd_ >= 0) ::close(fd_);
}

IoStatus FdTransport::send(const CanFrame& f) {
  if (!f.valid()) return IoStatus::Malformed;
  can_frame k{};
  k.can_id = f.id | (f.extended ? CAN_EFF_FLAG : 0u) | (f.remote ? CAN_RTR_FLAG : 0u) | (f.error ? CAN_ERR_FLAG : 0u);
  k.len = f.len;
  std::memcpy(k.data, f.data.data(), kMaxDataBytes);
  while (true) {
    const ssize_t n = ::send(fd_, &k, sizeof k, MSG_NOSIGNAL);
    if (n == ssize_t(sizeof k)) return IoStatus::Ok;
    if (n < 0 && errno == EINTR) continue;
    errno_ = n < 0 ? errno : EIO;
    return (errno_ == EPIPE || errno_ == ECONNRESET) ? IoStatus::Closed : IoStatus::Error;
  }
}

IoStatus FdTransport::receive(CanFrame& f, double timeout) {
  pollfd p{fd_, POLLIN, 0};
  const int ms = timeout < 0 ? -1 : int(std::min(std::ceil(timeout * 1e3), 3.6e6));
  int r;
  do {
    r = ::poll(&p, 1, ms);
  } while (r < 0 && errno == EINTR);
  if (r < 0) {
    errno_ = errno;
    return IoStatus::Error;
  }
  if (r == 0) return IoStatus::Timeout;
  // One extra byte shows a record that is longer than a can_frame (SEQPACKET truncates it).
  unsigned char buf[sizeof(can_frame) + 1];
  ssize_t n;
  do {
    n = ::recv(fd_, buf, sizeof buf, 0);
  } while (n < 0 && errno == EINTR);
  if (n == 0) return IoStatus::Closed;
  if (n < 0) {
    errno_ = errno;
    return (errno_ == ECONNRESET) ? IoStatus::Closed : IoStatus::Error;
  }
  if (n != ssize_t(sizeof(can_frame))) return IoStatus::Malformed;
  can_frame k;
  std::memcpy(&k, buf, sizeof k);
  CanFrame g;
  g.extended = (k.can_id & CAN_EFF_FLAG) != 0;
  g.remote = (k.can_id & CAN_RTR_FLAG) != 0;
  g.error = (k.can_id & CAN_ERR_FLAG) != 0;
  g.id = k.can_id & (g.extended || g.error ? CAN_EFF_MASK : CAN_SFF_MASK);
  if (!g.extended && !g.error && (k.can_id & CAN_EFF_MASK) > CAN_SFF_MASK) return IoStatus::Malformed;
  if (k.len > kMaxDataBytes) return IoStatus::Malformed;
  g.len = k.len;
  std::memcpy(g.data.data(), k.data, kMaxDataBytes);
  for (std::size_t i = g.len; i < kMaxDataBytes; ++i) g.data[i] = 0;  // bytes past len are not the frame's
  f = g;
  return IoStatus::Ok;
}

std::pair<FdTransport, FdTransport> FdTransport::pair() {
  int sv[2];
  if (::socketpair(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0, sv) != 0)
    throw std::system_error(errno, std::generic_category(), "socketpair(AF_UNIX, SOCK_SEQPACKET)");
  return {FdTransport(sv[0]), FdTransport(sv[1])};
}

FdTransport FdTransport::open_socketcan(const std::string& iface) {
  if (iface.empty() || iface.size() >= IFNAMSIZ) throw std::system_error(EINVAL, std::generic_category(), "CAN interface name '" + iface + "'");
  const int fd = ::socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW);
  if (fd < 0) throw std::system_error(errno, std::generic_category(), "socket(PF_CAN, SOCK_RAW, CAN_RAW) for " + iface);
  FdTransport t(fd);
  ifreq ifr{};
  std::strncpy(ifr.ifr_name, iface.c_str(), IFNAMSIZ - 1);
  if (::ioctl(fd, SIOCGIFINDEX, &ifr) < 0) throw std::system_error(errno, std::generic_category(), "no CAN interface '" + iface + "'");
  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifr.ifr_ifindex;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) < 0)
    throw std::system_error(errno, std::generic_category(), "bind to CAN interface '" + iface + "'");
  return t;
}

bool FdTransport::socketcan_available() {
  const int fd = ::socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW);
  if (fd < 0) return false;
  ::close(fd);
  return true;
}

}  // namespace ars::can
