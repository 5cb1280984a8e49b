/* Types of the stress driver (tests/stress_driver.c): one entry per generated function.
 *
 * The table (stress_table.h, written by tests/cdriver.py from manifest.json) typedefs real_t and
 * int_t to the model's types, includes this header and defines STRESS_FUNCS[] and STRESS_N_FUNCS.
 */
#ifndef STRESS_DRIVER_H_INCLUDED
#define STRESS_DRIVER_H_INCLUDED

#define STRESS_MAX_ARGS 8

typedef int (*stress_raw_fn)(const real_t** arg, real_t** res, int_t* iw, real_t* w, int mem);
typedef int (*stress_work_fn)(int_t* sz_arg, int_t* sz_res, int_t* sz_iw, int_t* sz_w);
typedef int_t (*stress_count_fn)(void);
/* The plain-array <symbol>_eval wrapper, called with in[i] and out[j] (every argument an array, scalars of length 1). */
typedef int (*stress_eval_fn)(real_t* const* in, real_t* const* out);

typedef struct {
    const char* name;
    stress_raw_fn fn;
    stress_work_fn work;
    stress_count_fn n_in_fn, n_out_fn;
    stress_eval_fn eval;
    int n_in, n_out;
    int in_size[STRESS_MAX_ARGS], out_size[STRESS_MAX_ARGS];
} stress_fn;

#endif
