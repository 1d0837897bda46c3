// Same-machine baseline for evslip's ARC*: the reference algorithm of ialzugaray/arc_star_ros
// (arc_star/src/arc_star_detector.cc, Alzugaray & Chli, RA-L 2018), written anew, standard
// library only, with the reference's cost structure:
//   - double timestamps in two per-polarity SAEs (`sae`, filtered) plus two `sae_latest`
//     (every event), each a width x height plane indexed x + y * width, as the reference's
//     column-major Eigen::MatrixXd(240, 180) indexed (x, y);
//   - the same-polarity 50 ms filter with its opposite-polarity exception, then the 4-pixel
//     border, both evaluated on every event;
//   - on each circle a search for the (first) newest element, then the greedy arc growth over
//     ALL n - 1 iterations with modulo indices and no early exit;
//   - the small circle (16 px, arcs 3..6 or 10..13) gates the large one (20 px, 4..8 / 12..16);
//   - one out-of-line call per event, as the reference's isCorner in its own translation unit.
// Timestamps are fed as microseconds in a double with a 50000 filter: the same double
// arithmetic as the reference's seconds with a 0.050 filter, but exact on integers, so the
// filter decides exactly as evslip's integer one (`--seconds` feeds t * 1e-6 and 0.050 instead).
//
// Input: the raw bytes numpy writes with `events.tofile(path)` for evslip's EVENT_DTYPE, a packed
// 13-byte record (t int64 at 0, x uint16 at 8, y uint16 at 10, p int8 at 12), little-endian.
//
//   arcstar_baseline EVENTS.bin REPEATS [LABELS.u8] [--seconds] [--init-never]
//
// Each repeat starts from a fresh state: all SAEs zero as in the reference, or (`--init-never`)
// -infinity, which mirrors evslip's NEVER sentinel (they differ only if events come within the
// first filter period after t = 0 or at t <= 0). Only the detection loop is timed
// (steady_clock). Prints one line: `ns_per_event=<best of REPEATS> corners=<n> events=<n>`.
// LABELS gets one byte per event, 1 = corner.

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <limits>
#include <string>
#include <vector>

namespace {

struct Event {  // the reference application's in-memory event
  double t;
  int x, y;
  bool p;
};

constexpr int kWidth = 240;
constexpr int kHeight = 180;
constexpr int kBorder = 4;

// Bresenham circles as (dx, dy), clockwise from straight below; the order drives the growth.
constexpr int kCircle3[16][2] = {{0, 3},   {1, 3},   {2, 2},   {3, 1},   {3, 0},  {3, -1},
                                 {2, -2},  {1, -3},  {0, -3},  {-1, -3}, {-2, -2}, {-3, -1},
                                 {-3, 0},  {-3, 1},  {-2, 2},  {-1, 3}};
constexpr int kCircle4[20][2] = {{0, 4},   {1, 4},   {2, 3},   {3, 2},   {4, 1},   {4, 0},
                                 {4, -1},  {3, -2},  {2, -3},  {1, -4},  {0, -4},  {-1, -4},
                                 {-2, -3}, {-3, -2}, {-4, -1}, {-4, 0},  {-4, 1},  {-3, 2},
                                 {-2, 3},  {-1, 4}};

class ArcStar {
 public:
  ArcStar(double filter, double initial)
      : filter_(filter),
        sae_{std::vector<double>(kWidth * kHeight, initial),
             std::vector<double>(kWidth * kHeight, initial)},
        latest_{std::vector<double>(kWidth * kHeight, initial),
                std::vector<double>(kWidth * kHeight, initial)} {}

  __attribute__((noinline)) bool is_corner(double et, int ex, int ey, bool ep);

 private:
  // One circle: returns whether the final length of the newest arc is accepted.
  template <int N>
  bool arc_accepted(const std::vector<double>& s, int ex, int ey, const int (&c)[N][2],
                    int min_len, int max_len) const {
    auto at = [&](int i) { return s[(ex + c[i][0]) + (ey + c[i][1]) * kWidth]; };
    int newest = 0;
    double seg_min = at(0);  // the arc's oldest value; for now the newest element's value
    for (int i = 1; i < N; ++i) {
      const double v = at(i);
      if (v > seg_min) {
        seg_min = v;
        newest = i;
      }
    }
    int left = (newest - 1 + N) % N;   // next candidate counter-clockwise
    int right = (newest + 1) % N;      // next candidate clockwise
    double lv = at(left), rv = at(right);
    double lmin = lv, rmin = rv;       // oldest value seen on each side so far
    int it = 1;
    for (; it < min_len; ++it) {       // the first extensions join the arc unconditionally
      if (rv > lv) {
        if (rmin < seg_min) seg_min = rmin;
        right = (right + 1) % N;
        rv = at(right);
        if (rv < rmin) rmin = rv;
      } else {
        if (lmin < seg_min) seg_min = lmin;
        left = (left - 1 + N) % N;
        lv = at(left);
        if (lv < lmin) lmin = lv;
      }
    }
    int length = min_len;
    for (; it < N; ++it) {             // then the newer side joins if not older than the arc
      if (rv > lv) {
        if (rv >= seg_min) {
          length = it + 1;
          if (rmin < seg_min) seg_min = rmin;
        }
        right = (right + 1) % N;
        rv = at(right);
        if (rv < rmin) rmin = rv;
      } else {
        if (lv >= seg_min) {
          length = it + 1;
          if (lmin < seg_min) seg_min = lmin;
        }
        left = (left - 1 + N) % N;
        lv = at(left);
        if (lv < lmin) lmin = lv;
      }
    }
    return length <= max_len || (length >= N - max_len && length <= N - min_len);
  }

  double filter_;
  std::vector<double> sae_[2];
  std::vector<double> latest_[2];
};

bool ArcStar::is_corner(double et, int ex, int ey, bool ep) {
  const int pol = ep ? 1 : 0;
  const int pixel = ex + ey * kWidth;
  double& t_last = latest_[pol][pixel];
  const double t_last_inv = latest_[1 - pol][pixel];
  // a repeat of the same polarity within the filter period is dropped, unless the opposite
  // polarity fired at this pixel since
  const bool keep = et > t_last + filter_ || t_last_inv > t_last;
  t_last = et;
  if (!keep) return false;
  sae_[pol][pixel] = et;
  if (ex < kBorder || ex >= kWidth - kBorder || ey < kBorder || ey >= kHeight - kBorder) {
    return false;
  }
  const std::vector<double>& s = sae_[pol];
  return arc_accepted(s, ex, ey, kCircle3, 3, 6) && arc_accepted(s, ex, ey, kCircle4, 4, 8);
}

constexpr std::size_t kRecord = 13;

bool read_events(const std::string& path, bool seconds, std::vector<Event>& out) {
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f) return false;
  const std::streamsize size = f.tellg();
  if (size < 0 || size % static_cast<std::streamsize>(kRecord) != 0) return false;
  std::vector<char> raw(static_cast<std::size_t>(size));
  f.seekg(0);
  if (!f.read(raw.data(), size)) return false;
  const std::size_t n = raw.size() / kRecord;
  out.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const char* r = raw.data() + i * kRecord;
    std::int64_t t;
    std::uint16_t x, y;
    std::int8_t p;
    std::memcpy(&t, r, 8);
    std::memcpy(&x, r + 8, 2);
    std::memcpy(&y, r + 10, 2);
    std::memcpy(&p, r + 12, 1);
    if (x >= kWidth || y >= kHeight) {
      std::cerr << "event " << i << " is outside the 240 x 180 sensor\n";
      return false;
    }
    out[i] = Event{seconds ? static_cast<double>(t) * 1e-6 : static_cast<double>(t), x, y,
                   p != 0};
  }
  return true;
}

}  // namespace

int main(int argc, char* argv[]) {
  std::vector<std::string> pos;
  bool seconds = false, never = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--seconds") {
      seconds = true;
    } else if (a == "--init-never") {
      never = true;
    } else {
      pos.push_back(a);
    }
  }
  if (pos.size() < 2 || pos.size() > 3) {
    std::cerr << "usage: " << argv[0]
              << " EVENTS.bin REPEATS [LABELS.u8] [--seconds] [--init-never]\n";
    return 2;
  }
  const int repeats = std::atoi(pos[1].c_str());
  if (repeats < 1) {
    std::cerr << "REPEATS must be a positive integer\n";
    return 2;
  }
  std::vector<Event> events;
  if (!read_events(pos[0], seconds, events)) {
    std::cerr << "cannot read " << pos[0] << " as packed 13-byte evslip events\n";
    return 1;
  }
  const double filter = seconds ? 0.050 : 50000.0;
  const double initial = never ? -std::numeric_limits<double>::infinity() : 0.0;

  std::vector<std::uint8_t> labels(events.size());
  double best_ns = std::numeric_limits<double>::infinity();
  std::size_t corners = 0;
  for (int r = 0; r < repeats; ++r) {
    ArcStar detector(filter, initial);  // fresh state, outside the timed loop
    std::size_t count = 0;
    const auto start = std::chrono::steady_clock::now();
    for (std::size_t i = 0, n = events.size(); i < n; ++i) {
      const Event& e = events[i];
      const bool corner = detector.is_corner(e.t, e.x, e.y, e.p);
      labels[i] = corner;
      count += corner;
    }
    const auto stop = std::chrono::steady_clock::now();
    const double ns = std::chrono::duration<double, std::nano>(stop - start).count();
    if (ns < best_ns) best_ns = ns;
    corners = count;
  }
  if (pos.size() == 3) {
    std::ofstream out(pos[2], std::ios::binary);
    out.write(reinterpret_cast<const char*>(labels.data()),
              static_cast<std::streamsize>(labels.size()));
    if (!out) {
      std::cerr << "cannot write " << pos[2] << "\n";
      return 1;
    }
  }
  std::printf("ns_per_event=%.3f corners=%zu events=%zu\n",
              events.empty() ? 0.0 : best_ns / static_cast<double>(events.size()), corners,
              events.size());
  return 0;
}
