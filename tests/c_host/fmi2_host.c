/* A minimal FMI 2.0 co-simulation host in C: loads an FMU's binary with dlopen and runs it.
 *
 * It is not a Python process and sets nothing up for Python: it proves that
 * VibratingScreen.fmu works for a plain C/C++ importer (the FMU's loader finds libpython
 * and numpy itself; docs/fmu.md, "Hosts"), and that such a host can return from main
 * normally (no _exit around pythonfmu's exit-time double free).
 *
 * usage: fmi2_host UNZIPDIR MODEL_IDENTIFIER GUID STOP_TIME STEP [r:VR=VALUE | i:VR=VALUE |
 *                  b:VR=0/1 | o:VR]...
 *   r/i/b set a Real/Integer/Boolean start value before initialisation; o:VR adds a Real
 *   output column. Prints CSV rows "time,out1,out2,..." after every step to stdout, then
 *   checks on the same instance:
 *   - fmi2GetFMUstate halfway, run on, fmi2SetFMUstate, run the second half again: the
 *     outputs must be bitwise identical ("state-replay identical" on stderr);
 *   - the same through fmi2SerializeFMUstate / fmi2DeSerializeFMUstate;
 *   - a doStep of size 0 must be rejected (not fmi2OK).
 * Exit status 0 only if all of that holds.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAX_OUT 64

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s status %d %s] ", instance ? instance : "?", (int)status,
            category ? category : "");
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) {
        fprintf(stderr, "missing symbol %s: %s\n", name, dlerror());
        exit(2);
    }
    return p;
}

#define CHECK(call)                                                                   \
    do {                                                                              \
        fmi2Status s_ = (call);                                                       \
        if (s_ != fmi2OK) {                                                           \
            fprintf(stderr, "%s failed with status %d\n", #call, (int)s_);            \
            return 1;                                                                 \
        }                                                                             \
    } while (0)

typedef struct {
    fmi2DoStepTYPE *doStep;
    fmi2GetRealTYPE *getReal;
} Api;

/* Run n steps from t0; store the outputs of every step in rows (n x nout). */
static int run(const Api *api, fmi2Component c, double t0, double h, int n,
               const fmi2ValueReference *out_vr, int nout, double *rows, int print) {
    for (int k = 0; k < n; k++) {
        double t = t0 + k * h;
        fmi2Status s = api->doStep(c, t, h, fmi2True);
        if (s != fmi2OK) {
            fprintf(stderr, "fmi2DoStep at t = %.17g failed with status %d\n", t, (int)s);
            return 1;
        }
        double *row = rows + (size_t)k * nout;
        if (api->getReal(c, out_vr, nout, row) != fmi2OK) {
            fprintf(stderr, "fmi2GetReal failed\n");
            return 1;
        }
        if (print) {
            printf("%.17g", t0 + (k + 1) * h);
            for (int i = 0; i < nout; i++) printf(",%.17g", row[i]);
            printf("\n");
        }
    }
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 6) {
        fprintf(stderr, "usage: %s UNZIPDIR MODEL_IDENTIFIER GUID STOP_TIME STEP [r:VR=V|i:VR=V|"
                        "b:VR=V|o:VR]...\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1], *model = argv[2], *guid = argv[3];
    double stop = atof(argv[4]), h = atof(argv[5]);
    char path[4096], resources[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
        return 2;
    }
    fmi2InstantiateTYPE *instantiate = sym(lib, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = sym(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = sym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exitInit = sym(lib, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE *setReal = sym(lib, "fmi2SetReal");
    fmi2SetIntegerTYPE *setInteger = sym(lib, "fmi2SetInteger");
    fmi2SetBooleanTYPE *setBoolean = sym(lib, "fmi2SetBoolean");
    fmi2GetFMUstateTYPE *getState = sym(lib, "fmi2GetFMUstate");
    fmi2SetFMUstateTYPE *setState = sym(lib, "fmi2SetFMUstate");
    fmi2FreeFMUstateTYPE *freeState = sym(lib, "fmi2FreeFMUstate");
    fmi2SerializedFMUstateSizeTYPE *stateSize = sym(lib, "fmi2SerializedFMUstateSize");
    fmi2SerializeFMUstateTYPE *serialize = sym(lib, "fmi2SerializeFMUstate");
    fmi2DeSerializeFMUstateTYPE *deserialize = sym(lib, "fmi2DeSerializeFMUstate");
    fmi2TerminateTYPE *terminate = sym(lib, "fmi2Terminate");
    fmi2FreeInstanceTYPE *freeInstance = sym(lib, "fmi2FreeInstance");
    Api api = {sym(lib, "fmi2DoStep"), sym(lib, "fmi2GetReal")};

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("c_host", fmi2CoSimulation, guid, resources, &cb, fmi2False,
                                  fmi2True);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate failed\n");
        return 1;
    }
    CHECK(setup(c, fmi2False, 0.0, 0.0, fmi2True, stop));
    fmi2ValueReference out_vr[MAX_OUT];
    int nout = 0;
    for (int a = 6; a < argc; a++) {
        char kind = argv[a][0];
        fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[a] + 2, NULL, 10);
        const char *eq = strchr(argv[a], '=');
        if (kind == 'o') {
            if (nout < MAX_OUT) out_vr[nout++] = vr;
        } else if (eq && kind == 'r') {
            fmi2Real v = atof(eq + 1);
            CHECK(setReal(c, &vr, 1, &v));
        } else if (eq && kind == 'i') {
            fmi2Integer v = atoi(eq + 1);
            CHECK(setInteger(c, &vr, 1, &v));
        } else if (eq && kind == 'b') {
            fmi2Boolean v = atoi(eq + 1) ? fmi2True : fmi2False;
            CHECK(setBoolean(c, &vr, 1, &v));
        } else {
            fprintf(stderr, "bad argument %s\n", argv[a]);
            return 2;
        }
    }
    CHECK(enter(c));
    CHECK(exitInit(c));

    int n = (int)(stop / h + 0.5), half = n / 2;
    double *rows = calloc((size_t)n * nout + 1, sizeof(double));
    double *again = calloc((size_t)n * nout + 1, sizeof(double));
    if (run(&api, c, 0.0, h, half, out_vr, nout, rows, 1)) return 1;
    fmi2FMUstate state = NULL;
    CHECK(getState(c, &state));
    size_t size = 0;
    CHECK(stateSize(c, state, &size));
    fmi2Byte *bytes = malloc(size);
    CHECK(serialize(c, state, bytes, size));
    double *second = rows + (size_t)half * nout;
    if (run(&api, c, half * h, h, n - half, out_vr, nout, second, 1)) return 1;

    CHECK(setState(c, state));
    if (run(&api, c, half * h, h, n - half, out_vr, nout, again, 0)) return 1;
    if (memcmp(second, again, sizeof(double) * (size_t)(n - half) * nout) != 0) {
        fprintf(stderr, "state-replay differs after fmi2SetFMUstate\n");
        return 1;
    }
    fmi2FMUstate restored = NULL;
    CHECK(deserialize(c, bytes, size, &restored));
    CHECK(setState(c, restored));
    if (run(&api, c, half * h, h, n - half, out_vr, nout, again, 0)) return 1;
    if (memcmp(second, again, sizeof(double) * (size_t)(n - half) * nout) != 0) {
        fprintf(stderr, "state-replay differs after fmi2DeSerializeFMUstate\n");
        return 1;
    }
    fprintf(stderr, "state-replay identical (%zu bytes serialised)\n", size);
    if (api.doStep(c, n * h, 0.0, fmi2True) == fmi2OK) {
        fprintf(stderr, "a doStep of size 0 was accepted\n");
        return 1;
    }
    fprintf(stderr, "zero step rejected\n");
    freeState(c, &state);
    freeState(c, &restored);
    CHECK(terminate(c));
    freeInstance(c);
    free(bytes);
    free(rows);
    free(again);
    return 0;
}
