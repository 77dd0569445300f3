
static inline double wb_fmax1(double x, double y) { return (x >= y || y != y) ? x : y; }
static inline double wb_fmin1(double x, double y) { return (x <= y || y != y) ? x : y; }
#define fmax wb_fmax1
#define fmin wb_fmin1
