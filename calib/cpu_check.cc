// Refuses to run a build for an x86-64 level (EXCAVIEW_ARCH, CMakeLists.txt) on a CPU without
// it, with a reason instead of an illegal instruction somewhere later. This file is compiled for
// the baseline x86-64 whatever the rest of the build targets (calib/CMakeLists.txt), and the
// check runs as a constructor ahead of every other one (priority 101: the lowest that is not
// reserved), before code built for the higher level can run. The link pulls it into every
// program that uses calib, as the linker would otherwise leave out an object file that nothing
// refers to.
#include <cstdio>
#include <cstdlib>

#include <unistd.h>

extern "C" const char excaview_cpu_check_anchor = 0;

namespace {

#if defined(EXCAVIEW_BUILT_FOR_LEVEL)
__attribute__((constructor(101))) void RefuseAnOlderCpu() {
  __builtin_cpu_init();
  // The variable lets a test see the refusal on a CPU that has the level.
  if (__builtin_cpu_supports(EXCAVIEW_BUILT_FOR_LEVEL) && std::getenv("EXCAVIEW_TEST_REFUSE_CPU") == nullptr) return;
  std::fprintf(stderr,
               "excaview: this program was built for %s, which this CPU does not have;\n"
               "rebuild with -DEXCAVIEW_ARCH=default (EXCAVIEW_CMAKE_ARGS for scripts/build)\n",
               EXCAVIEW_BUILT_FOR_LEVEL);
  _exit(70);  // EX_SOFTWARE; no destructors, no buffered output of code that never ran
}
#endif

}  // namespace
