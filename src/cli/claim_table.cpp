#include "cli/claim_table.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <utility>

namespace psmnet::cli {

// Zeroed memory is an empty slot: lock-free atomics have no other state, in either process.
struct ClaimTable::Slot {
  std::atomic<std::uint64_t> key;       // hash of the key, 0 = free
  std::atomic<std::uint32_t> owner;     // Party, 0 while the claimer is writing it
  std::atomic<std::uint32_t> finished;  // 1 once done()
};
static_assert(std::atomic<std::uint64_t>::is_always_lock_free && std::atomic<std::uint32_t>::is_always_lock_free,
              "the table is shared between processes: its atomics must not take a lock");

namespace {

constexpr std::size_t kBytes = ClaimTable::kSlots * 16;

std::uint64_t hash(const std::string& s) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
  return h == 0 ? 1 : h;
}

}  // namespace

ClaimTable::~ClaimTable() {
  if (slots_) munmap(slots_, kBytes);
  if (fd_ >= 0) close(fd_);
}

ClaimTable::ClaimTable(ClaimTable&& o) noexcept : fd_(std::exchange(o.fd_, -1)), slots_(std::exchange(o.slots_, nullptr)) {}

ClaimTable& ClaimTable::operator=(ClaimTable&& o) noexcept {
  if (this != &o) {
    this->~ClaimTable();
    fd_ = std::exchange(o.fd_, -1);
    slots_ = std::exchange(o.slots_, nullptr);
  }
  return *this;
}

ClaimTable ClaimTable::create() {
  ClaimTable t;
  int fd = memfd_create("psmnet-cl-claims", MFD_CLOEXEC);
  if (fd < 0) return t;
  // Above the standard descriptors, so that the helper's dup2 onto fd 3 never meets fd 3 itself.
  if (fd < 10) {
    const int high = fcntl(fd, F_DUPFD_CLOEXEC, 10);
    close(fd);
    if (high < 0) return t;
    fd = high;
  }
  if (ftruncate(fd, off_t(kBytes)) != 0) {
    close(fd);
    return t;
  }
  return attach(fd);
}

ClaimTable ClaimTable::attach(int fd) {
  ClaimTable t;
  struct stat st {};
  if (fd < 0 || fstat(fd, &st) != 0 || std::size_t(st.st_size) != kBytes) return t;
  void* p = mmap(nullptr, kBytes, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
  if (p == MAP_FAILED) return t;
  t.fd_ = fd;
  t.slots_ = static_cast<Slot*>(p);
  return t;
}

ClaimTable::Slot* ClaimTable::find(const std::string& key, bool insert, bool* inserted) {
  const std::uint64_t h = hash(key);
  for (std::size_t i = 0; i < kSlots; ++i) {
    Slot& s = slots_[(h + i) % kSlots];
    std::uint64_t k = s.key.load();
    if (k == 0 && insert && s.key.compare_exchange_strong(k, h)) {
      *inserted = true;
      return &s;
    }
    if (k == h) return &s;  // (k is what the failed exchange found)
    if (k == 0) return nullptr;
  }
  return nullptr;
}

ClaimTable::Claim ClaimTable::claim(const std::string& key, Party me) {
  if (!slots_) return Claim::Mine;
  bool inserted = false;
  Slot* s = find(key, /*insert=*/true, &inserted);
  if (!s) return Claim::Mine;
  if (inserted) {
    s->owner.store(std::uint32_t(me));
    return Claim::Mine;
  }
  if (s->owner.load() == std::uint32_t(me)) return Claim::Mine;
  return s->finished.load() ? Claim::TheirsDone : Claim::TheirsPending;
}

void ClaimTable::done(const std::string& key) {
  if (!slots_) return;
  bool inserted = false;
  if (Slot* s = find(key, /*insert=*/false, &inserted)) s->finished.store(1);
}

}  // namespace psmnet::cli
