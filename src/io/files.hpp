// Files the user names, read and written without harming them.
//
// Inputs: check_input_file refuses anything but a regular file before it is opened (a FIFO with no
// writer would block open() for ever, /dev/zero would be read until memory runs out) and caps text inputs.
//
// Outputs: write_file_atomic writes a regular file (or a new name) through NAME.tmp-NNNNNN in the same
// folder, renamed over NAME at the end, so a failure never leaves a truncated file. It never renames over
// anything that is not a regular file: a symlink has its final target replaced (the link stays a link),
// and character devices, FIFOs and /dev/stdout, /dev/stderr, /dev/fd/N, /proc/self/fd/N are written
// directly (no temporary, no rename). Block devices, sockets and folders are refused.
//
// Interrupted writes: every temporary in flight is listed in a fixed-size, lock-free registry, and
// remove_temporaries_on_signal() (psmnet-cl calls it once at start) installs SIGINT/SIGTERM/SIGHUP
// handlers that unlink them and then die of the same signal. That registry is the library's one piece of
// global state: a signal handler gets no context argument, so what it must clean up has to be where it
// can find it. Temporaries left by a process that died another way (SIGKILL, power loss) are removed by
// the next write of the same NAME: only our own names (NAME.tmp-000000 .. 000063), only regular files,
// only when no live writer holds them (each writer keeps an flock on its temporary until the rename).
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>

namespace psmnet::io {

// The user's cache folder: $XDG_CACHE_HOME, else $HOME/.cache; "" when neither is set. psmnet-cl keeps its
// tile cache, program binaries and first-run stamps in its "psmnet-cl" folder there.
std::string user_cache_dir();

// What a text input (a --list, a tile cache) may be at most. A real one is far smaller.
constexpr std::uintmax_t kMaxTextInputBytes = std::uintmax_t(16) << 20;

// When path exists: Error(Io) "WHAT 'PATH' is a FIFO, not a regular file" (a folder, a character device,
// ...) without opening it, or, with max_bytes > 0, "WHAT 'PATH' is N bytes, more than the 16 MiB a WHAT
// may be". A path that does not exist (or cannot be examined) passes: the caller's open reports it.
void check_input_file(const std::string& path, const std::string& what, std::uintmax_t max_bytes = 0);

// Writes `bytes` to path as described above. Throws psmnet::Error(Io) naming path; on failure the old
// file is left as it was and no temporary remains.
void write_file_atomic(const std::string& path, const std::string& bytes);

// The temporaries of `target` that write_file_atomic creates: target + ".tmp-000000" .. ".tmp-000063"
// (a fixed set, so a write finds the stale ones without listing the folder). True when `name` (a file
// name, no folder) is one of them.
bool is_temporary_of(const std::string& name, const std::string& target_name);

// Installs the SIGINT, SIGTERM and SIGHUP handlers that remove in-flight temporaries and then re-raise
// the signal with its default action (so the exit status says which signal ended the process). A signal
// the process ignores (nohup) stays ignored. Call once, from main, before any write.
void remove_temporaries_on_signal();

}  // namespace psmnet::io
