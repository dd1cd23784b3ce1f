#include "io/files.hpp"

#include <fcntl.h>
#include <pthread.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <climits>
#include <csignal>
#include <cstdio>
#include <cstring>

#include "psmnet/error.hpp"

namespace psmnet::io {

std::string user_cache_dir() {
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) return x;
  if (const char* h = std::getenv("HOME"); h && *h) return std::string(h) + "/.cache";
  return "";
}

namespace {

std::string quoted(const std::string& path) { return "'" + path + "'"; }

const char* kind_of(mode_t mode) {
  if (S_ISDIR(mode)) return "a folder";
  if (S_ISFIFO(mode)) return "a FIFO";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISSOCK(mode)) return "a socket";
  return "a special file";
}

// ---- the registry of temporaries in flight (see files.hpp: the one piece of global state) ----------

constexpr int kSlots = 64;
constexpr std::size_t kSlotPathBytes = 4096;
enum SlotState : int { kFree = 0, kFilling = 1, kInFlight = 2, kTakenByHandler = 3 };

struct Slot {
  std::atomic<int> state{kFree};
  char path[kSlotPathBytes];
};
static_assert(std::atomic<int>::is_always_lock_free, "the signal handler reads the slots' state");

Slot g_in_flight[kSlots];

// Lists tmp (just created, signals blocked: see create_temporary) for the handler. -1 when the registry
// is full or the path too long: that temporary is then only removed by the next write of its target.
int register_temporary(const std::string& tmp) {
  if (tmp.size() >= kSlotPathBytes) return -1;
  for (int i = 0; i < kSlots; ++i) {
    int expected = kFree;
    if (!g_in_flight[i].state.compare_exchange_strong(expected, kFilling)) continue;
    std::memcpy(g_in_flight[i].path, tmp.c_str(), tmp.size() + 1);
    g_in_flight[i].state.store(kInFlight);
    return i;
  }
  return -1;
}

void unregister_temporary(int slot) {
  if (slot < 0) return;
  int expected = kInFlight;
  // kTakenByHandler: a handler on another thread is unlinking it and is about to end the process.
  while (!g_in_flight[slot].state.compare_exchange_strong(expected, kFree)) {
    expected = kInFlight;
    ::pause();
  }
}

extern "C" void remove_temporaries_and_reraise(int sig) {
  const int saved_errno = errno;
  for (Slot& s : g_in_flight) {
    int expected = kInFlight;
    if (s.state.compare_exchange_strong(expected, kTakenByHandler)) ::unlink(s.path);
  }
  errno = saved_errno;
  // Default action, delivered when this handler returns and the signal is unblocked: the process ends
  // of `sig`, as it would have without the handler.
  struct sigaction dfl {};
  dfl.sa_handler = SIG_DFL;
  sigemptyset(&dfl.sa_mask);
  ::sigaction(sig, &dfl, nullptr);
  ::raise(sig);
}

// ---- writing ---------------------------------------------------------------------------------------

// The descriptor a /dev/stdout-like path stands for, or -1. Such paths are links into /proc whose target
// ("pipe:[1234]", a terminal) cannot be replaced: they are written through the open descriptor.
int descriptor_of(const std::string& p) {
  if (p == "/dev/stdin") return 0;
  if (p == "/dev/stdout") return 1;
  if (p == "/dev/stderr") return 2;
  for (const char* prefix : {"/dev/fd/", "/proc/self/fd/"}) {
    const std::size_t n = std::strlen(prefix);
    if (p.size() > n && p.compare(0, n, prefix) == 0 && p.find_first_not_of("0123456789", n) == std::string::npos &&
        p.size() - n < 9)
      return std::stoi(p.substr(n));
  }
  return -1;
}

std::string parent_of(const std::string& p) {
  const std::size_t slash = p.find_last_of('/');
  if (slash == std::string::npos) return "";
  return slash == 0 ? "/" : p.substr(0, slash);
}

std::string join(const std::string& dir, const std::string& name) {
  if (dir.empty()) return name;
  return dir.back() == '/' ? dir + name : dir + "/" + name;
}

// Follows symlinks of the last component: the file a write to `path` must replace. Stops at a
// descriptor path (/dev/stdout) and at a name that does not exist yet (a dangling link creates it).
std::string resolve_links(const std::string& path) {
  std::string p = path;
  for (int depth = 0; depth < 40; ++depth) {
    struct stat st {};
    if (descriptor_of(p) >= 0 || ::lstat(p.c_str(), &st) != 0 || !S_ISLNK(st.st_mode)) return p;
    char buf[PATH_MAX];
    const ssize_t n = ::readlink(p.c_str(), buf, sizeof buf - 1);
    if (n <= 0) return p;
    std::string target(buf, std::size_t(n));
    p = target[0] == '/' ? target : join(parent_of(p), target);
  }
  throw Error(ErrorCode::Io, "cannot write " + quoted(path) + ": too many levels of symbolic links");
}

// PSMNET_INJECT_ENOSPC=<part of a path>: writes of paths containing it fail as on a full disk (tests: a
// test cannot fill a real disk without privileges).
bool injected_write_failure(const std::string& path) {
  const char* inject = std::getenv("PSMNET_INJECT_ENOSPC");
  return inject && *inject && path.find(inject) != std::string::npos;
}

// Errors end in strerror's text ("No space left on device"), which batch runs stop on.
void write_all(int fd, const std::string& bytes, const std::string& path) {
  if (injected_write_failure(path))
    throw Error(ErrorCode::Io, "failed writing " + quoted(path) + " (" + std::strerror(ENOSPC) + ")");
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0)
      throw Error(ErrorCode::Io, "failed writing " + quoted(path) + " (" + std::strerror(n < 0 ? errno : EIO) + ")");
    done += std::size_t(n);
  }
}

// NAME.tmp-000000 .. NAME.tmp-000063: a fixed set, so that the stale ones of NAME are found by trying
// these names (microseconds) instead of listing the folder (tens of milliseconds per write in a folder
// of 10,000 outputs). Concurrent writers of one NAME take different candidates (O_EXCL).
constexpr int kCandidates = 64;

std::string candidate(const std::string& target, int k) {
  char suffix[16];
  std::snprintf(suffix, sizeof suffix, ".tmp-%06d", k);
  return target + suffix;
}

// Candidates of target whose writer is gone: nobody holds their flock (a live writer keeps it until its
// rename). Anything that is not a regular file is left alone.
void remove_stale_temporaries(const std::string& target) {
  for (int k = 0; k < kCandidates; ++k) {
    const std::string p = candidate(target, k);
    const int fd = ::open(p.c_str(), O_RDONLY | O_NOFOLLOW | O_NONBLOCK | O_NOCTTY | O_CLOEXEC);
    if (fd < 0) continue;
    struct stat held {}, named {};
    // Still the file that was opened (not a new writer's file of the same name) when it is unlinked.
    if (::fstat(fd, &held) == 0 && S_ISREG(held.st_mode) && ::flock(fd, LOCK_EX | LOCK_NB) == 0 &&
        ::lstat(p.c_str(), &named) == 0 && named.st_ino == held.st_ino && named.st_dev == held.st_dev)
      ::unlink(p.c_str());
    ::close(fd);
  }
}

// Creates and registers a free candidate with SIGINT/SIGTERM/SIGHUP blocked in this thread, so a
// handler here either finds it registered or finds nothing of ours. (A handler running on another
// thread in that instant misses it; it is then stale, and the next write of target removes it.)
int create_temporary(const std::string& target, const std::string& path, std::string& tmp, int& slot) {
  sigset_t block, old;
  sigemptyset(&block);
  for (int sig : {SIGINT, SIGTERM, SIGHUP}) sigaddset(&block, sig);
  for (int k = 0; k < kCandidates; ++k) {
    tmp = candidate(target, k);
    ::pthread_sigmask(SIG_BLOCK, &block, &old);
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOCTTY | O_CLOEXEC, 0666);
    const int err = errno;
    if (fd >= 0) slot = register_temporary(tmp);
    ::pthread_sigmask(SIG_SETMASK, &old, nullptr);
    if (fd >= 0) return fd;
    if (err != EEXIST) throw Error(ErrorCode::Io, "cannot write " + quoted(path) + " (" + std::strerror(err) + ")");
  }
  throw Error(ErrorCode::Io, "cannot write " + quoted(path) + ": " + std::to_string(kCandidates) +
                                 " other writes of it are in flight");
}

void write_replacing(const std::string& target, const std::string& bytes, const std::string& path) {
  remove_stale_temporaries(target);
  int fd = -1, slot = -1;
  std::string tmp;
  while (fd < 0) {
    fd = create_temporary(target, path, tmp, slot);
    // Held until the rename: it tells remove_stale_temporaries of other writers that this one is alive.
    // Another writer's sweep that came between open and flock has unlinked it: take another name.
    struct stat st {};
    if (::flock(fd, LOCK_EX) == 0 && ::fstat(fd, &st) == 0 && st.st_nlink == 0) {
      ::close(fd), fd = -1;
      unregister_temporary(slot);
    }
  }
  auto discard = [&] {
    ::unlink(tmp.c_str());
    ::close(fd);
    unregister_temporary(slot);
  };
  try {
    write_all(fd, bytes, path);
  } catch (...) {
    discard();
    throw;
  }
  if (::rename(tmp.c_str(), target.c_str()) != 0) {
    const int err = errno;
    discard();
    throw Error(ErrorCode::Io, "cannot write " + quoted(path) + " (rename failed: " + std::strerror(err) + ")");
  }
  ::close(fd);
  unregister_temporary(slot);
}

}  // namespace

bool is_temporary_of(const std::string& name, const std::string& target_name) {
  for (int k = 0; k < kCandidates; ++k)
    if (name == candidate(target_name, k)) return true;
  return false;
}

void check_input_file(const std::string& path, const std::string& what, std::uintmax_t max_bytes) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) return;
  if (!S_ISREG(st.st_mode))
    throw Error(ErrorCode::Io, what + " " + quoted(path) + " is " + kind_of(st.st_mode) + ", not a regular file");
  if (max_bytes > 0 && std::uintmax_t(st.st_size) > max_bytes)
    throw Error(ErrorCode::Io, what + " " + quoted(path) + " is " + std::to_string(st.st_size) + " bytes, more than the " +
                                   std::to_string(max_bytes >> 20) + " MiB a " + what + " may be");
}

void write_file_atomic(const std::string& path, const std::string& bytes) {
  const std::string target = resolve_links(path);
  if (const int fd = descriptor_of(target); fd >= 0) {
    std::fflush(nullptr);  // what the program printed before goes first
    write_all(fd, bytes, path);
    return;
  }
  struct stat st {};
  if (::stat(target.c_str(), &st) == 0 && !S_ISREG(st.st_mode)) {
    if (!S_ISCHR(st.st_mode) && !S_ISFIFO(st.st_mode))
      throw Error(ErrorCode::Io, "cannot write " + quoted(path) + ": it is " + kind_of(st.st_mode));
    // A device or a FIFO: written in place (opening a FIFO waits for its reader, as a shell's > would).
    const int fd = ::open(target.c_str(), O_WRONLY | O_NOCTTY | O_CLOEXEC);
    if (fd < 0) throw Error(ErrorCode::Io, "cannot write " + quoted(path) + " (" + std::strerror(errno) + ")");
    try {
      write_all(fd, bytes, path);
    } catch (...) {
      ::close(fd);
      throw;
    }
    ::close(fd);
    return;
  }
  write_replacing(target, bytes, path);
}

void remove_temporaries_on_signal() {
  for (int sig : {SIGINT, SIGTERM, SIGHUP}) {
    struct sigaction old {};
    if (::sigaction(sig, nullptr, &old) != 0 || old.sa_handler == SIG_IGN) continue;
    struct sigaction sa {};
    sa.sa_handler = remove_temporaries_and_reraise;
    sigfillset(&sa.sa_mask);  // one handler at a time
    ::sigaction(sig, &sa, nullptr);
  }
}

}  // namespace psmnet::io
