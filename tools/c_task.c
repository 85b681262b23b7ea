/* A C task shaped like the plant's tick, for tools/c_task_floor.py.

   Every `period_us`, released at absolute times on CLOCK_MONOTONIC, it touches one byte in
   each of `pages` pages spread over 64 times their span (as a Python heap spreads the
   objects one plant tick uses) and writes (release, wake-up latency, work time) in ns.
   With 1024 pages its work takes about as long as a plant tick (30-40 us here), so its
   deadline misses show what this machine does to a task of the plant's shape written in C.

   usage: c_task CPU PRIORITY PAGES PERIOD_US SECONDS OUT.bin   (PRIORITY 0: no SCHED_FIFO) */
#define _GNU_SOURCE
#include <sched.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

#define PAGE 4096L
#define SPREAD 64L

static volatile sig_atomic_t stop_requested = 0;
static void on_signal(int sig) { (void)sig; stop_requested = 1; }

static int64_t now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000LL + t.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 7) {
        fprintf(stderr, "usage: %s CPU PRIORITY PAGES PERIOD_US SECONDS OUT.bin\n", argv[0]);
        return 2;
    }
    int cpu = atoi(argv[1]), priority = atoi(argv[2]);
    long pages = atol(argv[3]), period_ns = atol(argv[4]) * 1000L, seconds = atol(argv[5]);
    const char *out_path = argv[6];
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);

    cpu_set_t cpus;
    CPU_ZERO(&cpus);
    CPU_SET(cpu, &cpus);
    if (sched_setaffinity(0, sizeof cpus, &cpus) != 0) perror("c_task: affinity not applied");
    struct sched_param param = {.sched_priority = priority};
    if (priority > 0 && sched_setscheduler(0, SCHED_FIFO, &param) != 0) perror("c_task: SCHED_FIFO not applied");

    volatile char *memory = malloc(pages * SPREAD * PAGE);
    long n_steps = seconds * 1000000000L / period_ns;
    int64_t *log = calloc(n_steps * 3, sizeof *log);
    if (!memory || !log) { fprintf(stderr, "c_task: out of memory\n"); return 1; }
    memset((char *)memory, 1, pages * SPREAD * PAGE);  /* every page resident before the loop */
    if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) perror("c_task: mlockall not applied");

    int64_t t0 = (now_ns() / 1000000 + 100) * 1000000;  /* 100 ms from now, on a millisecond */
    long step;
    for (step = 0; step < n_steps && !stop_requested; step++) {
        int64_t release = t0 + step * period_ns;
        struct timespec at = {release / 1000000000, release % 1000000000};
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &at, NULL) != 0 && !stop_requested) {}
        int64_t wake = now_ns();
        for (long i = 0; i < pages; i++) memory[i * SPREAD * PAGE + ((step * 64) & (PAGE - 1))]++;
        int64_t end = now_ns();
        log[step * 3] = release;
        log[step * 3 + 1] = wake - release;
        log[step * 3 + 2] = end - wake;
    }
    FILE *out = fopen(out_path, "wb");
    if (!out || fwrite(log, sizeof *log, step * 3, out) != (size_t)(step * 3)) { perror(out_path); return 1; }
    fclose(out);
    return 0;
}
