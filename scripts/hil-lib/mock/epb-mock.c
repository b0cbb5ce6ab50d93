/* epb-mock: a stand-in for epb-estimator, to test scripts/hil itself
 * (`scripts/hil --mock`) before and apart from the real daemon.  It is
 * not the product and models nothing real: a first-order lag per pressure.
 *
 *   epb-mock run --interface IF [--config F] [--record F]
 *   epb-mock replay [--config F] INPUT [-o OUT] [--csv F]
 *
 * Speaks the DBC's IDs: EPB_Status 18FF102D in (EPB_DeliveryPressure,
 * 0.05 kPa/bit, bytes 0-1 LE); EPBE_Pressure 0CFF3080 and EPBE_Mechanics
 * 0CFF3180 every 10 ms, EPBE_Health 18FF3280 every 1 s, with 4-bit
 * counters and CRC-8 SAE J1850 in the last byte.  1 ms ticks on absolute
 * CLOCK_MONOTONIC deadlines (an input frame is used from the first tick
 * at or after its kernel receive time, so late wakes change nothing); the interface is reopened every 100 ms while
 * it is missing; SIGTERM/SIGINT end it with status 0.  --record writes the
 * input frames stamped with the tick that used them, after a
 * `# epb-mock start=SEC.USEC` line, so `replay` puts its ticks on the same
 * grid and reproduces the run.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <math.h>
#include <net/if.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <time.h>
#include <unistd.h>

#define IN_ID 0x18FF102Du
#define OUT_P 0x0CFF3080u
#define OUT_M 0x0CFF3180u
#define OUT_H 0x18FF3280u

static volatile sig_atomic_t stop;
static void on_sig(int s) { (void)s; stop = 1; }

static uint8_t crc8(const uint8_t *d, int n) {
  uint8_t c = 0xFF;
  for (int i = 0; i < n; i++) {
    c ^= d[i];
    for (int b = 0; b < 8; b++) c = (c & 0x80) ? (uint8_t)((c << 1) ^ 0x1D) : (uint8_t)(c << 1);
  }
  return c ^ 0xFF;
}

struct model {
  double p_in, pipe, chamber;
  long last_in_tick; /* -1: none yet */
  unsigned cnt_p, cnt_m, cnt_h;
};

static void step(struct model *m) {
  m->pipe += (m->p_in - m->pipe) * 0.001 / 0.05;
  m->chamber += (m->pipe - m->chamber) * 0.001 / 0.2;
}

static int status(const struct model *m, long k) {
  if (m->last_in_tick < 0 || k - m->last_in_tick > 1000) return 2;
  if (k - m->last_in_tick > 100) return 1;
  return 0;
}

static void put16(uint8_t *d, double v, double scale) {
  long r = lround(v / scale);
  if (r < 0) r = 0;
  if (r > 0xFAFF) r = 0xFAFF;
  d[0] = (uint8_t)(r & 0xFF);
  d[1] = (uint8_t)(r >> 8);
}

/* the frames due at tick k (0..3 of them) */
static int outputs(struct model *m, long k, struct can_frame *f) {
  int n = 0, st = status(m, k);
  if (k % 10 == 0) {
    memset(&f[n], 0, sizeof f[n]);
    f[n].can_id = OUT_P | CAN_EFF_FLAG;
    f[n].can_dlc = 8;
    if (st == 2) {
      memset(f[n].data, 0xFF, 4);
      f[n].data[4] = 7 | (2 << 4);
    } else {
      put16(f[n].data, m->pipe, 0.05);
      put16(f[n].data + 2, m->chamber, 0.05);
      f[n].data[4] = (uint8_t)((m->chamber > 400 ? 0 : 2) | (st << 4));
    }
    f[n].data[6] = (uint8_t)(m->cnt_p++ & 15);
    f[n].data[7] = crc8(f[n].data, 7);
    n++;
    memset(&f[n], 0, sizeof f[n]);
    f[n].can_id = OUT_M | CAN_EFF_FLAG;
    f[n].can_dlc = 8;
    put16(f[n].data, st == 2 ? 700 : m->chamber * 0.1, 0.01);
    put16(f[n].data + 2, st == 2 ? 70000 : m->chamber * 10, 1);
    f[n].data[6] = (uint8_t)(m->cnt_m++ & 15);
    f[n].data[7] = crc8(f[n].data, 7);
    n++;
  }
  if (k % 1000 == 0) {
    memset(&f[n], 0, sizeof f[n]);
    f[n].can_id = OUT_H | CAN_EFF_FLAG;
    f[n].can_dlc = 8;
    f[n].data[4] = (uint8_t)(m->cnt_h++ & 0xFF);
    n++;
  }
  return n;
}

static void fmt(FILE *o, double t, const char *ifn, const struct can_frame *f) {
  fprintf(o, "(%.6f) %s %08X#", t, ifn, f->can_id & CAN_EFF_MASK);
  for (int i = 0; i < f->can_dlc; i++) fprintf(o, "%02X", f->data[i]);
  fputc('\n', o);
}

static int open_can(const char *ifn) {
  unsigned idx = if_nametoindex(ifn);
  if (!idx) return -1;
  int s = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK, CAN_RAW);
  if (s < 0) return -1;
  struct can_filter flt = {IN_ID | CAN_EFF_FLAG, CAN_EFF_FLAG | CAN_EFF_MASK};
  setsockopt(s, SOL_CAN_RAW, CAN_RAW_FILTER, &flt, sizeof flt);
  int one = 1;
  setsockopt(s, SOL_SOCKET, SO_TIMESTAMP, &one, sizeof one);
  struct sockaddr_can a = {.can_family = AF_CAN, .can_ifindex = (int)idx};
  if (bind(s, (struct sockaddr *)&a, sizeof a) < 0) {
    close(s);
    return -1;
  }
  return s;
}

/* one frame with its kernel receive time (realtime seconds); 1 ok, 0 none, -1 error */
static int recv_ts(int s, struct can_frame *f, double *t) {
  char ctl[CMSG_SPACE(sizeof(struct timeval))];
  struct iovec iov = {f, sizeof *f};
  struct msghdr mh = {.msg_iov = &iov, .msg_iovlen = 1, .msg_control = ctl, .msg_controllen = sizeof ctl};
  ssize_t r = recvmsg(s, &mh, MSG_DONTWAIT);
  if (r < 0) return (errno == EAGAIN || errno == EINTR) ? 0 : -1;
  if (r != (ssize_t)sizeof *f) return 0;
  *t = 0;
  for (struct cmsghdr *c = CMSG_FIRSTHDR(&mh); c; c = CMSG_NXTHDR(&mh, c))
    if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_TIMESTAMP) {
      struct timeval tv;
      memcpy(&tv, CMSG_DATA(c), sizeof tv);
      *t = tv.tv_sec + tv.tv_usec / 1e6;
    }
  return 1;
}

static double now_rt(void) {
  struct timeval tv;
  gettimeofday(&tv, NULL);
  return tv.tv_sec + tv.tv_usec / 1e6;
}

static int run(const char *ifn, const char *rec) {
  struct sigaction sa = {.sa_handler = on_sig};
  sigaction(SIGTERM, &sa, NULL);
  sigaction(SIGINT, &sa, NULL);
  FILE *rf = NULL;
  if (rec && !(rf = fopen(rec, "w"))) {
    fprintf(stderr, "epb-mock: %s: %s\n", rec, strerror(errno));
    return 66;
  }
  struct model m = {.last_in_tick = -1};
  struct timespec dl;
  clock_gettime(CLOCK_MONOTONIC, &dl);
  double start = now_rt();
  if (rf) fprintf(rf, "# epb-mock start=%.6f\n", start);
  int s = open_can(ifn);
  if (s < 0) fprintf(stderr, "epb-mock: %s not there, waiting\n", ifn);
  long misses = 0;
  /* A frame is used from the first tick at or after its kernel receive
   * time, as replay does, even when a late wake makes the loop catch up:
   * one frame that belongs to a later tick waits in `pend`. */
  struct can_frame pend;
  long pend_k = -1;
  for (long k = 0; !stop; k++) {
    struct can_frame f[3], in;
    int got = 0;
    if (s < 0 && k % 100 == 0 && (s = open_can(ifn)) >= 0) fprintf(stderr, "epb-mock: %s open\n", ifn);
    if (pend_k >= 0 && pend_k <= k) {
      in = pend;
      m.p_in = (in.data[0] | in.data[1] << 8) * 0.05;
      got = 1;
      pend_k = -1;
    }
    while (s >= 0 && pend_k < 0) {
      double t_rx;
      int r = recv_ts(s, &in, &t_rx);
      if (r > 0) {
        long k_rx = t_rx > 0 ? (long)ceil((t_rx - start) * 1000.0 - 1e-6) : k;
        if (k_rx > k) {
          pend = in;
          pend_k = k_rx;
          break;
        }
        m.p_in = (in.data[0] | in.data[1] << 8) * 0.05;
        got = 1;
        continue;
      }
      if (r < 0) {
        fprintf(stderr, "epb-mock: recv: %s, reopening\n", strerror(errno));
        close(s);
        s = -1;
      }
      break;
    }
    if (got) {
      m.last_in_tick = k;
      if (rf) {
        struct can_frame rec_f = in;
        fmt(rf, start + k * 0.001, ifn, &rec_f);
      }
    }
    step(&m);
    int n = outputs(&m, k, f);
    for (int i = 0; i < n && s >= 0; i++)
      if (send(s, &f[i], sizeof f[i], MSG_DONTWAIT) < 0 && errno != EAGAIN && errno != ENOBUFS) {
        fprintf(stderr, "epb-mock: send: %s, reopening\n", strerror(errno));
        close(s);
        s = -1;
      }
    dl.tv_nsec += 1000000;
    if (dl.tv_nsec >= 1000000000) dl.tv_sec++, dl.tv_nsec -= 1000000000;
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    if (now.tv_sec > dl.tv_sec || (now.tv_sec == dl.tv_sec && now.tv_nsec > dl.tv_nsec)) misses++;
    else clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &dl, NULL);
  }
  if (rf) fclose(rf);
  if (s >= 0) close(s);
  fprintf(stderr, "epb-mock: stopped, %ld late ticks\n", misses);
  return 0;
}

static int replay(const char *inp, const char *out, const char *csv) {
  FILE *in = fopen(inp, "r");
  if (!in) {
    fprintf(stderr, "epb-mock: %s: %s\n", inp, strerror(errno));
    return 66;
  }
  FILE *o = out ? fopen(out, "w") : stdout, *c = csv ? fopen(csv, "w") : NULL;
  if (c) fputs("channel,t_s,p_epb_kpa,p_pipe_kpa,p_chamber_kpa,stroke_mm,clamp_force_n,phase\n", c);
  struct model m = {.last_in_tick = -1};
  char line[512];
  double start = -1, t;
  int aligned = 0;
  long k = 0, next_k = -1;
  double next_p = 0;
  char ifn[64] = "can0";
  int have = 0;
  for (;;) {
    if (!have) {
      if (!fgets(line, sizeof line, in)) break;
      if (sscanf(line, "# epb-mock start=%lf", &t) == 1) {
        start = t, aligned = 1;
        continue;
      }
      char ids[32], data[64] = "";
      unsigned id;
      if (sscanf(line, "(%lf) %63s %31[^#]#%63s", &t, ifn, ids, data) < 3) continue;
      id = (unsigned)strtoul(ids, NULL, 16);
      if (id != IN_ID || strlen(data) < 4) continue;
      unsigned b0, b1;
      sscanf(data, "%2x%2x", &b0, &b1);
      if (start < 0) start = t;
      double rel = (t - start) * 1000.0;
      next_k = aligned ? lround(rel) : (long)ceil(rel - 1e-6);
      next_p = (b0 | b1 << 8) * 0.05;
      have = 1;
    }
    for (; k < next_k; k++) {
      struct can_frame f[3];
      step(&m);
      int n = outputs(&m, k, f);
      for (int i = 0; i < n; i++) fmt(o, start + k * 0.001, ifn, &f[i]);
      if (c) fprintf(c, "epb,%.3f,%.2f,%.2f,%.2f,%.3f,%.1f,Released\n", k * 0.001, m.p_in, m.pipe, m.chamber,
                     m.chamber * 0.1, m.chamber * 10);
    }
    m.p_in = next_p;
    m.last_in_tick = k;
    have = 0;
  }
  long end = k + 500; /* half a second past the last input */
  for (; k < end && start >= 0; k++) {
    struct can_frame f[3];
    step(&m);
    int n = outputs(&m, k, f);
    for (int i = 0; i < n; i++) fmt(o, start + k * 0.001, ifn, &f[i]);
    if (c) fprintf(c, "epb,%.3f,%.2f,%.2f,%.2f,%.3f,%.1f,Released\n", k * 0.001, m.p_in, m.pipe, m.chamber,
                   m.chamber * 0.1, m.chamber * 10);
  }
  if (o != stdout) fclose(o);
  if (c) fclose(c);
  fclose(in);
  return 0;
}

int main(int argc, char **argv) {
  if (argc < 2) return 2;
  const char *ifn = "can0", *rec = NULL, *out = NULL, *csv = NULL, *inp = NULL;
  for (int i = 2; i < argc; i++) {
    if (!strcmp(argv[i], "--help")) {
      printf("Usage: epb-mock %s %s\n", argv[1],
             !strcmp(argv[1], "run") ? "[--config F] [--interface IF] [--record F]"
                                     : "[--config F] [INPUT] [-o OUT] [--csv F]");
      return 0;
    }
    if (i + 1 < argc && !strcmp(argv[i], "--interface")) ifn = argv[++i];
    else if (i + 1 < argc && !strcmp(argv[i], "--record")) rec = argv[++i];
    else if (i + 1 < argc && !strcmp(argv[i], "--config")) ++i;
    else if (i + 1 < argc && !strcmp(argv[i], "-o")) out = argv[++i];
    else if (i + 1 < argc && !strcmp(argv[i], "--csv")) csv = argv[++i];
    else if (argv[i][0] != '-') inp = argv[i];
    else return 2;
  }
  if (!strcmp(argv[1], "run")) return run(ifn, rec);
  if (!strcmp(argv[1], "replay") && inp) return replay(inp, out, csv);
  return 2;
}
