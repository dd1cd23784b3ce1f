// LD_PRELOADed into psmnet-cl by tests/test_files.cpp. When PSMNET_TEST_HOLD_RENAME names a file, the
// rename of a temporary (a name holding ".tmp-") writes the temporary's path to that file and then
// waits for ever instead: the test signals the process while its write is in flight, at a known moment.
#include <dlfcn.h>
#include <fcntl.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <string>

namespace {
using RenameFn = int (*)(const char*, const char*);
RenameFn real_rename() { return reinterpret_cast<RenameFn>(dlsym(RTLD_NEXT, "rename")); }
}  // namespace

extern "C" int rename(const char* from, const char* to) {
  const char* note = std::getenv("PSMNET_TEST_HOLD_RENAME");
  if (!note || !*note || !std::strstr(from, ".tmp-")) return real_rename()(from, to);
  const std::string part = std::string(note) + ".part";
  const int fd = ::open(part.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
  if (fd >= 0) {
    (void)!::write(fd, from, std::strlen(from));
    ::close(fd);
    real_rename()(part.c_str(), note);  // the note appears whole
  }
  for (;;) ::pause();
}
