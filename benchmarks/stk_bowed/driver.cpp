// STK Bowed peer for benchmarks/bench_peer.py: times the tick loop of a continuously bowed
// stk::Bowed (the Synthesis ToolKit's waveguide bowed string, Debian libstk-dev).
//
// usage: bowed_driver FS F0 SECONDS
//   FS: sample rate (Hz), F0: string frequency (Hz), SECONDS: simulated duration timed.
// Prints one JSON line: {"ns_per_sample": ..., "wall_ns_per_sample": ..., "samples": ...,
// "checksum": ...}: thread CPU time (a busy shared machine disturbs it less than wall time)
// and wall time per sample of the tick loop. Construction and the bow's attack (one simulated
// second before the timed loop) are not timed; the checksum (sum of |y|) keeps the compiler
// from dropping the loop.
#include <stk/Bowed.h>

#include <time.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>

static double thread_cpu_ns() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return 1e9 * static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec);
}

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: %s FS F0 SECONDS\n", argv[0]);
    return 2;
  }
  const double fs = std::atof(argv[1]), f0 = std::atof(argv[2]), seconds = std::atof(argv[3]);
  if (!(fs > 0.0) || !(f0 > 0.0) || !(seconds > 0.0)) {
    std::fprintf(stderr, "FS, F0 and SECONDS must be positive (got %s %s %s)\n", argv[1],
                 argv[2], argv[3]);
    return 2;
  }
  stk::Stk::setSampleRate(fs);
  stk::Bowed bowed(f0);
  bowed.noteOn(f0, 0.8);  // bow pressure/velocity envelope up, bowing from here on
  double checksum = 0.0;
  const long warm = static_cast<long>(fs);  // the ADSR attack, untimed
  for (long i = 0; i < warm; ++i) checksum += std::fabs(bowed.tick());
  const long n = static_cast<long>(seconds * fs);
  const double c0 = thread_cpu_ns();
  const auto t0 = std::chrono::steady_clock::now();
  for (long i = 0; i < n; ++i) checksum += std::fabs(bowed.tick());
  const auto t1 = std::chrono::steady_clock::now();
  const double cpu = thread_cpu_ns() - c0;
  const double wall = std::chrono::duration<double, std::nano>(t1 - t0).count();
  std::printf("{\"ns_per_sample\": %.3f, \"wall_ns_per_sample\": %.3f, \"samples\": %ld, "
              "\"checksum\": %.9g}\n", cpu / n, wall / n, n, checksum);
  return 0;
}
