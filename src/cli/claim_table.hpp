// Who compiles what on a first run shared by `infer` and its build helper (psmnet::CompileShare): a small
// table in shared memory (a memfd the helper inherits as a file descriptor), one slot per program build
// or first launch, claimed by whichever process gets there first and marked done once that compile is in
// the driver's cache. Nothing on disk, so nothing is left behind when either process is killed.
#pragma once
#include <cstdint>
#include <string>

namespace psmnet::cli {

class ClaimTable {
 public:
  // The two parties: the process that owns the table (infer) and the one it passes it to (the helper).
  enum class Party : std::uint32_t { Infer = 1, Helper = 2 };
  // What claim found: the step is this party's to do, or the other's, still compiling or done.
  enum class Claim { Mine, TheirsPending, TheirsDone };

  ClaimTable() = default;  // none: every claim is Mine
  ~ClaimTable();
  ClaimTable(ClaimTable&& o) noexcept;
  ClaimTable& operator=(ClaimTable&& o) noexcept;
  ClaimTable(const ClaimTable&) = delete;
  ClaimTable& operator=(const ClaimTable&) = delete;

  // A new table; none (false) where shared memory cannot be had (best effort, as the helper is).
  static ClaimTable create();
  // The table behind an inherited descriptor; none if it is not one.
  static ClaimTable attach(int fd);
  explicit operator bool() const { return slots_ != nullptr; }
  int fd() const { return fd_; }

  // The first party to claim a key gets Mine; the other gets TheirsPending until done(key), then TheirsDone.
  // A full table (more keys than slots) answers Mine: no coordination, never a wrong answer.
  Claim claim(const std::string& key, Party me);
  void done(const std::string& key);

  static constexpr std::size_t kSlots = 4096;

 private:
  struct Slot;
  Slot* find(const std::string& key, bool insert, bool* inserted);
  int fd_ = -1;
  Slot* slots_ = nullptr;
};

}  // namespace psmnet::cli
