/* pythonfmu_loader.c: the Linux binary of every FMU that build_fmu.py builds
 * (binaries/linux64/<modelIdentifier>.so), in front of pythonfmu 0.7.0's own binary, which
 * build_fmu.py ships beside it as binaries/linux64/libpythonfmu-export.so.
 *
 * pythonfmu's binary embeds a Python interpreter but does not link libpython, and it frees its
 * interpreter state twice when it is unloaded or the process exits (a namespace-scope
 * shared_ptr is destroyed by the C++ static destructors, then assigned again by the
 * library's destructor, finalizePythonInterpreter). This loader:
 *
 * 1. on the first fmi2Instantiate, makes libpython's symbols available: those already in
 *    the process (a Python host, or LD_PRELOAD), else the library named by
 *    PYTHONFMU_LIBPYTHON, else the one the FMU was built with (resources/python_runtime.txt:
 *    its path, then its soname through the dynamic linker's search path); if none loads,
 *    fmi2Instantiate returns NULL after logging what was tried and what to set;
 * 2. if no one has started the interpreter, starts it (without Python's signal handlers:
 *    the host keeps its Ctrl-C), with the build's PYTHONHOME and site directories when it is
 *    the build's libpython, and checks that the modules the FMU needs (numpy) import, else
 *    logs sys.path and what to set; it never finalises that interpreter (a host may still
 *    free instances from its own exit handlers, after which Python would be gone);
 * 3. loads pythonfmu's binary (RTLD_LOCAL) and forwards every FMI 2.0 function to it;
 * 4. empties pythonfmu's interpreter pointer (its exported finalizePythonInterpreter)
 *    before pythonfmu's static destructors run: at process exit from an atexit handler,
 *    registered after pythonfmu's binary was loaded and so run before its destructors; when
 *    the host unloads this library, from its destructor, which then unloads pythonfmu's.
 *    The pointer's destructor and the library destructor then both meet an empty pointer.
 *
 * PYTHONFMU_LOADER_TRACE=1 prints each step to stderr. Build (build_fmu.py does it):
 *   cc -shared -fPIC -O2 -std=c99 -I<fmpy>/c-code pythonfmu_loader.c -ldl -lpthread
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

#include "fmi2Functions.h"

#define REAL_BINARY "libpythonfmu-export.so"
#define RUNTIME_FILE "python_runtime.txt"
#define MAX_LIST 16
#define MSG_MAX 16384

/* ------------------------------------------------------------------ the Python C API */
/* Resolved at run time (libpython is not linked). Only functions of the stable ABI. */
typedef struct _object PyObject;
static struct {
    int (*IsInitialized)(void);
    void (*InitializeEx)(int);
    void (*SetPythonHome)(const wchar_t *);   /* optional (deprecated since 3.11) */
    wchar_t *(*DecodeLocale)(const char *, size_t *);
    void *(*EvalSaveThread)(void);
    PyObject *(*ImportModule)(const char *);
    PyObject *(*CallMethod)(PyObject *, const char *, const char *, ...);
    PyObject *(*SysGetObject)(const char *);
    PyObject *(*GetAttrString)(PyObject *, const char *);
    PyObject *(*ObjectStr)(PyObject *);
    const char *(*UnicodeAsUTF8)(PyObject *);
    void (*ErrFetch)(PyObject **, PyObject **, PyObject **);
    void (*ErrClear)(void);
    void (*DecRef)(PyObject *);
    int (*GILStateEnsure)(void);              /* PyGILState_STATE is an enum */
    void (*GILStateRelease)(int);
} py;

/* ------------------------------------------------------------------ pythonfmu's binary */
static struct {
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetDebugLoggingTYPE *SetDebugLogging;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2ResetTYPE *Reset;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2GetStringTYPE *GetString;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
    fmi2SetStringTYPE *SetString;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2GetDirectionalDerivativeTYPE *GetDirectionalDerivative;
    fmi2SetRealInputDerivativesTYPE *SetRealInputDerivatives;
    fmi2GetRealOutputDerivativesTYPE *GetRealOutputDerivatives;
    fmi2DoStepTYPE *DoStep;
    fmi2CancelStepTYPE *CancelStep;
    fmi2GetStatusTYPE *GetStatus;
    fmi2GetRealStatusTYPE *GetRealStatus;
    fmi2GetIntegerStatusTYPE *GetIntegerStatus;
    fmi2GetBooleanStatusTYPE *GetBooleanStatus;
    fmi2GetStringStatusTYPE *GetStringStatus;
    void (*finalize)(void); /* finalizePythonInterpreter: empties its interpreter pointer */
} real;

static void *real_handle;
static int exit_hook_registered;
static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;

/* What resources/python_runtime.txt says about the Python the FMU was built with. */
static struct {
    char version[32], libpython[PATH_MAX], soname[256], home[PATH_MAX];
    char sitedir[MAX_LIST][PATH_MAX];
    int n_sitedir;
    char require[MAX_LIST][128];
    int n_require;
    int found;
} rt;

/* ------------------------------------------------------------------ helpers */
static int tracing(void) {
    const char *t = getenv("PYTHONFMU_LOADER_TRACE");
    return t && *t && strcmp(t, "0") != 0;
}

static void trace(const char *fmt, ...) {
    if (!tracing()) return;
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "pythonfmu_loader: ");
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

/* Log through the importer's logger (the message is a printf format for it: '%' doubled),
 * or on stderr if it gave none. */
static void report(const fmi2CallbackFunctions *f, fmi2String instance, fmi2Status status,
                   const char *fmt, ...) {
    static __thread char msg[MSG_MAX], escaped[2 * MSG_MAX];   /* instances on many threads */
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    size_t j = 0;
    for (size_t i = 0; msg[i] && j + 2 < sizeof escaped; i++) {
        if (msg[i] == '%') escaped[j++] = '%';
        escaped[j++] = msg[i];
    }
    escaped[j] = '\0';
    if (f && f->logger) {
        f->logger(f->componentEnvironment, instance ? instance : "", status,
                  status == fmi2Fatal ? "logStatusFatal"
                  : status == fmi2Discard ? "logStatusDiscard" : "logStatusError", escaped);
    }
    if (!(f && f->logger) || tracing()) fprintf(stderr, "%s\n", msg);
}

static void append(char *buf, size_t n, const char *fmt, ...) {
    size_t len = strlen(buf);
    if (len + 1 >= n) return;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf + len, n - len, fmt, ap);
    va_end(ap);
}

static int is_dir(const char *p) {
    struct stat st;
    return p[0] && stat(p, &st) == 0 && S_ISDIR(st.st_mode);
}

static int hexval(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* fmuResourceLocation (file:///a/b%20c, file:/a/b, or a plain path) -> /a/b c */
static void uri_to_path(const char *uri, char *out, size_t n) {
    const char *p = uri ? uri : "";
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    }
    size_t j = 0;
    for (; *p && j + 1 < n; p++) {
        int hi, lo;
        if (p[0] == '%' && (hi = hexval(p[1])) >= 0 && (lo = hexval(p[2])) >= 0) {
            out[j++] = (char)(hi * 16 + lo);
            p += 2;
        } else {
            out[j++] = *p;
        }
    }
    out[j] = '\0';
    while (j > 1 && out[j - 1] == '/') out[--j] = '\0';
}

static void copy(char *dst, size_t n, const char *src) {
    snprintf(dst, n, "%s", src);
}

static void read_runtime(const char *resources) {
    char path[PATH_MAX + 64], line[PATH_MAX + 64];
    memset(&rt, 0, sizeof rt);
    snprintf(path, sizeof path, "%s/%s", resources, RUNTIME_FILE);
    FILE *fp = fopen(path, "r");
    if (!fp) {
        trace("no %s: only PYTHONFMU_LIBPYTHON or a libpython already loaded can be used", path);
        return;
    }
    rt.found = 1;
    while (fgets(line, sizeof line, fp)) {
        line[strcspn(line, "\r\n")] = '\0';
        if (line[0] == '#' || !strchr(line, '=')) continue;
        char *value = strchr(line, '=');
        *value++ = '\0';
        if (!strcmp(line, "version")) copy(rt.version, sizeof rt.version, value);
        else if (!strcmp(line, "libpython")) copy(rt.libpython, sizeof rt.libpython, value);
        else if (!strcmp(line, "soname")) copy(rt.soname, sizeof rt.soname, value);
        else if (!strcmp(line, "home")) copy(rt.home, sizeof rt.home, value);
        else if (!strcmp(line, "sitedir") && rt.n_sitedir < MAX_LIST)
            copy(rt.sitedir[rt.n_sitedir++], PATH_MAX, value);
        else if (!strcmp(line, "require") && rt.n_require < MAX_LIST)
            copy(rt.require[rt.n_require++], 128, value);
    }
    fclose(fp);
}

static void own_marker(void) {}

/* Folder of this library and its file name without ".so" (the model identifier). */
static int own_location(char *dir, size_t n, char *model, size_t m) {
    Dl_info info;
    char resolved[PATH_MAX];
    if (!dladdr((void *)&own_marker, &info) || !info.dli_fname) return 0;
    if (!realpath(info.dli_fname, resolved)) copy(resolved, sizeof resolved, info.dli_fname);
    char *slash = strrchr(resolved, '/');
    const char *base = slash ? slash + 1 : resolved;
    copy(model, m, base);
    char *dot = strstr(model, ".so");
    if (dot) *dot = '\0';
    if (slash) {
        *slash = '\0';
        copy(dir, n, resolved[0] ? resolved : "/");
    } else {
        copy(dir, n, ".");
    }
    return 1;
}

/* Python's current exception as text (and cleared). */
static void python_error(char *out, size_t n) {
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    py.ErrFetch(&type, &value, &tb);
    PyObject *obj = value ? value : type;
    PyObject *text = obj ? py.ObjectStr(obj) : NULL;
    const char *s = text ? py.UnicodeAsUTF8(text) : NULL;
    PyObject *tname = type ? py.GetAttrString(type, "__name__") : NULL;
    const char *t = tname ? py.UnicodeAsUTF8(tname) : NULL;
    snprintf(out, n, "%s: %s", t ? t : "error", s ? s : "(no message)");
    if (tname) py.DecRef(tname);
    if (text) py.DecRef(text);
    py.ErrClear();
    if (type) py.DecRef(type);
    if (value) py.DecRef(value);
    if (tb) py.DecRef(tb);
}

static void python_sys_path(char *out, size_t n) {
    PyObject *path = py.SysGetObject("path"); /* borrowed */
    PyObject *text = path ? py.ObjectStr(path) : NULL;
    const char *s = text ? py.UnicodeAsUTF8(text) : NULL;
    snprintf(out, n, "%s", s ? s : "?");
    if (text) py.DecRef(text);
    py.ErrClear();
}

#define RESOLVE(lib, field, name, required)                                              \
    do {                                                                                 \
        *(void **)(&py.field) = dlsym(lib, name);                                        \
        if (!py.field && (required)) {                                                   \
            snprintf(missing, n, "%s", name);                                            \
            return 0;                                                                    \
        }                                                                                \
    } while (0)

static int resolve_python(void *lib, char *missing, size_t n) {
    RESOLVE(lib, IsInitialized, "Py_IsInitialized", 1);
    RESOLVE(lib, InitializeEx, "Py_InitializeEx", 1);
    RESOLVE(lib, SetPythonHome, "Py_SetPythonHome", 0);
    RESOLVE(lib, DecodeLocale, "Py_DecodeLocale", 1);
    RESOLVE(lib, EvalSaveThread, "PyEval_SaveThread", 1);
    RESOLVE(lib, ImportModule, "PyImport_ImportModule", 1);
    RESOLVE(lib, CallMethod, "PyObject_CallMethod", 1);
    RESOLVE(lib, SysGetObject, "PySys_GetObject", 1);
    RESOLVE(lib, GetAttrString, "PyObject_GetAttrString", 1);
    RESOLVE(lib, ObjectStr, "PyObject_Str", 1);
    RESOLVE(lib, UnicodeAsUTF8, "PyUnicode_AsUTF8", 1);
    RESOLVE(lib, ErrFetch, "PyErr_Fetch", 1);
    RESOLVE(lib, ErrClear, "PyErr_Clear", 1);
    RESOLVE(lib, DecRef, "Py_DecRef", 1);
    RESOLVE(lib, GILStateEnsure, "PyGILState_Ensure", 1);
    RESOLVE(lib, GILStateRelease, "PyGILState_Release", 1);
    return 1;
}

/* ------------------------------------------------------------------ loading */
static const char *libpython_name(void) {
    return rt.soname[0] ? rt.soname : "libpython3.X.so.1.0";
}

/* Step 1: libpython's symbols in the global scope. Sets *lib to the handle to resolve them
 * from (RTLD_DEFAULT, which is NULL, if they were there already); 0 if none. */
static int find_libpython(const fmi2CallbackFunctions *f, fmi2String instance,
                          const char *model, void **lib) {
    *lib = RTLD_DEFAULT;
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        trace("libpython's symbols are already in the process");
        return 1;
    }
    static char tried[8192];
    tried[0] = '\0';
    const char *env = getenv("PYTHONFMU_LIBPYTHON");
    const char *candidates[2] = {rt.libpython, rt.soname};
    int from_env = env && *env;
    for (int i = 0; i < (from_env ? 1 : 2); i++) {
        const char *name = from_env ? env : candidates[i];
        if (!name[0]) continue;
        void *h = dlopen(name, RTLD_NOW | RTLD_GLOBAL);
        if (h) {
            trace("loaded %s%s", name, from_env ? " (PYTHONFMU_LIBPYTHON)" : "");
            *lib = h;
            return 1;
        }
        append(tried, sizeof tried, "%s%s: %s; ", name, from_env ? " (PYTHONFMU_LIBPYTHON)" : "",
               dlerror());
    }
    if (!tried[0]) append(tried, sizeof tried, "nothing (no resources/%s); ", RUNTIME_FILE);
    report(f, instance, fmi2Fatal,
           "%s.fmu: its binary runs Python and needs the shared library of Python %s (%s) "
           "with %s importable, but no libpython is loaded in this process and none could be "
           "loaded. Tried: %s"
           "Set PYTHONFMU_LIBPYTHON to the path of that library (print it with python%s -c "
           "\"import sysconfig, os; print(os.path.join(sysconfig.get_config_var('LIBDIR'), "
           "sysconfig.get_config_var('INSTSONAME')))\"), or add its folder to LD_LIBRARY_PATH; "
           "a Python built without --enable-shared has none.",
           model, rt.version[0] ? rt.version : "3", libpython_name(),
           rt.n_require ? rt.require[0] : "numpy", tried, rt.version[0] ? rt.version : "3");
    return 0;
}

static int same_file(const char *a, const char *b) {
    char ra[PATH_MAX], rb[PATH_MAX];
    if (!a[0] || !b[0] || !realpath(a, ra) || !realpath(b, rb)) return 0;
    return strcmp(ra, rb) == 0;
}

/* Step 2: start the interpreter if no one has. */
static int start_python(const fmi2CallbackFunctions *f, fmi2String instance, const char *model) {
    if (py.IsInitialized()) {
        trace("Python is already initialised (a Python host or a host embedding Python)");
        return 1;
    }
    Dl_info info;
    const char *lib = dladdr(*(void **)&py.IsInitialized, &info) && info.dli_fname
                          ? info.dli_fname : "?";
    int build_python = same_file(lib, rt.libpython);
    static wchar_t *home;
    const char *env_home = getenv("PYTHONHOME");
    if (build_python && !(env_home && *env_home) && is_dir(rt.home) && py.SetPythonHome) {
        home = py.DecodeLocale(rt.home, NULL);
        if (home) py.SetPythonHome(home);
        trace("PYTHONHOME for the interpreter: %s (the build's)", rt.home);
    }
    trace("starting Python from %s", lib);
    py.InitializeEx(0); /* 0: no signal handlers in the host */
    if (build_python) {
        PyObject *site = py.ImportModule("site");
        for (int i = 0; site && i < rt.n_sitedir; i++) {
            if (!is_dir(rt.sitedir[i])) continue;
            PyObject *r = py.CallMethod(site, "addsitedir", "s", rt.sitedir[i]);
            if (r) py.DecRef(r);
            else py.ErrClear();
            trace("site directory %s", rt.sitedir[i]);
        }
        if (site) py.DecRef(site);
        else py.ErrClear();
    }
    int ok = 1;
    for (int i = 0; i < rt.n_require && ok; i++) {
        PyObject *m = py.ImportModule(rt.require[i]);
        if (m) {
            py.DecRef(m);
            continue;
        }
        static char err[4096], path[8192];
        python_error(err, sizeof err);
        python_sys_path(path, sizeof path);
        report(f, instance, fmi2Fatal,
               "%s.fmu: the Python it started (%s) cannot import %s (%s); sys.path = %s. Set "
               "PYTHONPATH to the site-packages folder that has %s for this Python%s, or "
               "PYTHONFMU_LIBPYTHON to the libpython of a Python that has it.",
               model, lib, rt.require[i], err, path, rt.require[i],
               build_python ? "" : " (it is not the Python the FMU was built with; PYTHONHOME "
                                   "may be needed too if its standard library is not found)");
        ok = 0;
    }
    py.EvalSaveThread(); /* release the GIL; pythonfmu takes it per call */
    return ok;
}

#define REAL(field, name)                                                                \
    do {                                                                                 \
        *(void **)(&real.field) = dlsym(h, name);                                        \
        if (!real.field) {                                                               \
            missing = name;                                                              \
            goto fail;                                                                   \
        }                                                                                \
    } while (0)

static void exit_hook(void);

/* Step 3: pythonfmu's binary. */
static int load_real(const fmi2CallbackFunctions *f, fmi2String instance, const char *dir,
                     const char *model) {
    char path[PATH_MAX + 64];
    const char *missing = NULL;
    snprintf(path, sizeof path, "%s/%s", dir, REAL_BINARY);
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!h) {
        report(f, instance, fmi2Fatal, "%s.fmu: cannot load pythonfmu's binary %s: %s", model,
               path, dlerror());
        return 0;
    }
    REAL(Instantiate, "fmi2Instantiate");
    REAL(FreeInstance, "fmi2FreeInstance");
    REAL(SetDebugLogging, "fmi2SetDebugLogging");
    REAL(SetupExperiment, "fmi2SetupExperiment");
    REAL(EnterInitializationMode, "fmi2EnterInitializationMode");
    REAL(ExitInitializationMode, "fmi2ExitInitializationMode");
    REAL(Terminate, "fmi2Terminate");
    REAL(Reset, "fmi2Reset");
    REAL(GetReal, "fmi2GetReal");
    REAL(GetInteger, "fmi2GetInteger");
    REAL(GetBoolean, "fmi2GetBoolean");
    REAL(GetString, "fmi2GetString");
    REAL(SetReal, "fmi2SetReal");
    REAL(SetInteger, "fmi2SetInteger");
    REAL(SetBoolean, "fmi2SetBoolean");
    REAL(SetString, "fmi2SetString");
    REAL(GetFMUstate, "fmi2GetFMUstate");
    REAL(SetFMUstate, "fmi2SetFMUstate");
    REAL(FreeFMUstate, "fmi2FreeFMUstate");
    REAL(SerializedFMUstateSize, "fmi2SerializedFMUstateSize");
    REAL(SerializeFMUstate, "fmi2SerializeFMUstate");
    REAL(DeSerializeFMUstate, "fmi2DeSerializeFMUstate");
    REAL(GetDirectionalDerivative, "fmi2GetDirectionalDerivative");
    REAL(SetRealInputDerivatives, "fmi2SetRealInputDerivatives");
    REAL(GetRealOutputDerivatives, "fmi2GetRealOutputDerivatives");
    REAL(DoStep, "fmi2DoStep");
    REAL(CancelStep, "fmi2CancelStep");
    REAL(GetStatus, "fmi2GetStatus");
    REAL(GetRealStatus, "fmi2GetRealStatus");
    REAL(GetIntegerStatus, "fmi2GetIntegerStatus");
    REAL(GetBooleanStatus, "fmi2GetBooleanStatus");
    REAL(GetStringStatus, "fmi2GetStringStatus");
    REAL(finalize, "finalizePythonInterpreter");
    real_handle = h;
    if (!exit_hook_registered) {
        /* Registered after pythonfmu's binary was loaded, so it runs before that binary's
         * static destructors at exit (exit handlers run in reverse order). */
        atexit(exit_hook);
        exit_hook_registered = 1;
    }
    trace("loaded %s", path);
    return 1;
fail:
    report(f, instance, fmi2Fatal, "%s.fmu: pythonfmu's binary %s has no %s", model, path,
           missing);
    memset(&real, 0, sizeof real);
    dlclose(h);
    return 0;
}

static int load(fmi2String resources_uri, const fmi2CallbackFunctions *f, fmi2String instance) {
    char dir[PATH_MAX], model[PATH_MAX], resources[PATH_MAX], missing[64];
    if (!own_location(dir, sizeof dir, model, sizeof model)) {
        report(f, instance, fmi2Fatal, "pythonfmu_loader: cannot find its own file (dladdr)");
        return 0;
    }
    uri_to_path(resources_uri, resources, sizeof resources);
    read_runtime(resources);
    trace("%s: binaries in %s, resources in %s", model, dir, resources);
    void *lib;
    if (!find_libpython(f, instance, model, &lib)) return 0;
    if (!resolve_python(lib, missing, sizeof missing)) {
        report(f, instance, fmi2Fatal, "%s.fmu: the libpython found has no %s (Python 3.8 or "
               "newer is needed)", model, missing);
        return 0;
    }
    if (!start_python(f, instance, model)) return 0;
    return load_real(f, instance, dir, model);
}

/* ------------------------------------------------------------------ step 4: unloading */
static void exit_hook(void) {
    if (real.finalize) real.finalize();
}

__attribute__((destructor)) static void loader_unload(void) {
    exit_hook();
    if (real_handle) {
        void *h = real_handle;
        memset(&real, 0, sizeof real);
        real_handle = NULL;
        dlclose(h);
    }
}

/* ------------------------------------------------------------------ the FMI functions */
/* Step 5: what pythonfmu 0.7's C layer cannot report. Each instance the host gets is the
 * loader's, in front of pythonfmu's:
 * - statuses: pythonfmu returns fmi2OK, fmi2Discard (doStep returned False) or fmi2Fatal (a
 *   Python exception, after which its instance is released). The slave reports a refused
 *   call without raising, by logging its message with the status the call should return,
 *   and the loader returns the most severe status the slave logged during the call
 *   (fmi2Warning or fmi2Error), so a call in the wrong state gets fmi2Error with its
 *   message and the instance stays usable (FMI 2.0 section 2.1.3); bytes that are not a
 *   state, which the slave's static deserialiser cannot log, come back as a refusal object
 *   (refused_state below);
 * - fmi2Terminated: pythonfmu sets it on every fmi2Discard, so that fmpy's loop stops after
 *   the first discarded step even when a retry would succeed. Here the FMU asks to
 *   terminate only when a discarded step is retried unchanged (same time, same step size,
 *   no input set to another value in between): the FMU is deterministic, so that retry
 *   fails again, and nothing but a change by the master can get it further;
 * - logging: pythonfmu is given debug logging on and this loader's logger, which passes
 *   messages of fmi2Discard and above on always (they say why a call failed, as the FMU
 *   SDK's templates do) and the others as the host's loggingOn and categories say;
 * - arguments pythonfmu would crash or raise on (fmi2Fatal) are refused here with
 *   fmi2Error, naming the variable: a valueReference that is not one of the FMU's or not of
 *   the call's type, a Boolean other than fmi2True and fmi2False, a NULL or non-UTF-8 string.
 *   The variables come from resources/variables.txt (build_fmu.py writes it);
 * - reads: after initialisation the loader holds the values of the parameters (fixed) and
 *   of the inputs (the last value set), and a fmi2Get* call passes on only what it does
 *   not hold: an importer that reads every variable after every step (an observer) asks
 *   pythonfmu for the outputs alone, in one call. A state set or a reset forgets them. */
#define VARIABLES_FILE "variables.txt"

typedef struct {
    char type;              /* 'R'eal, 'I'nteger, 'B'oolean, 'S'tring */
    char causality;         /* 'p'arameter, 'i'nput, 'o'utput, 'l'ocal, ... */
    char name[128];
} Variable;

/* The values the loader holds for reads (see above), and scratch for the part of a read
 * it passes on. */
typedef struct {
    int on;                              /* after initialisation, until a reset or state */
    unsigned char *known;                /* per valueReference */
    fmi2Real *real;
    fmi2Integer *integer;
    fmi2Boolean *boolean;
    char **string;
    fmi2ValueReference *vr;              /* scratch: the valueReferences passed on ... */
    size_t *at;                          /* ... and where their values go */
    fmi2Real *real_out;
    fmi2Integer *integer_out;
    fmi2Boolean *boolean_out;
    fmi2String *string_out;
} Held;

typedef struct {
    fmi2Component inner;                 /* pythonfmu's instance */
    fmi2CallbackFunctions host;          /* the host's callbacks */
    fmi2CallbackFunctions relay;         /* given to pythonfmu: relay_logger in front */
    char name[256];
    int logging_on;
    char **categories;                   /* the host's fmi2SetDebugLogging categories */
    size_t n_categories;
    fmi2Status logged;                   /* most severe status the slave logged this call */
    Variable *vars;
    size_t n_vars;
    size_t max_state_bytes;              /* 0: no bound */
    int has_time_vr;                     /* the slave answers time_vr with its time */
    fmi2ValueReference time_vr;          /* past the modelDescription's: hosts are refused */
    Held held;
    fmi2Real *real_set;                  /* the last value set of each Real variable */
    unsigned char *real_seen;
    int discarded;                       /* the last doStep was discarded ... */
    fmi2Real discard_t, discard_h;       /* ... at this time, with this step */
    int changed;                         /* a value set since then differs */
    int wants_to_terminate;
    int fatal;                           /* a call returned fmi2Fatal: see INSTANCE */
    fmi2FMUstate sized_state;            /* the state whose bytes' size ... */
    size_t sized_bytes;                  /* ... was last asked for (state_size) */
    char guid[64];                       /* the modelDescription's, from variables.txt */
} Instance;

/* The category of a message as the modelDescription declares them: pythonfmu logs some
 * with none (NULL) or its own "cppfmu"; those go as the logStatus* of their status. */
static fmi2String declared_category(fmi2String category, fmi2Status status) {
    if (category && *category && strcmp(category, "cppfmu") != 0) return category;
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

/* No categories given, or "logAll" among them (declared "Log all messages."): every one. */
static int category_enabled(const Instance *in, fmi2String category) {
    if (in->n_categories == 0) return 1;
    for (size_t i = 0; i < in->n_categories; i++)
        if (!strcmp(in->categories[i], "logAll") || !strcmp(in->categories[i], category))
            return 1;
    return 0;
}

static void relay_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                         fmi2String category, fmi2String message, ...) {
    Instance *in = (Instance *)env;
    if (status > in->logged && status <= fmi2Fatal) in->logged = status;
    if (!in->host.logger) return;
    category = declared_category(category, status);
    if (status >= fmi2Discard || (in->logging_on && category_enabled(in, category))) {
        /* FMI's logger takes a printf format: hosts format it (fmpy's logger proxy,
           libcosim), so the slave's text goes with each '%' doubled, or "within 2% of"
           would reach the user as a conversion ("%o" printed a number in its place) */
        fmi2CallbackLogger log = in->host.logger;
        const char *text = message ? message : "";
        size_t n = 0, percent = 0;
        for (const char *c = text; *c; c++, n++)
            if (*c == '%') percent++;
        if (!percent) {
            log(in->host.componentEnvironment, name, status, category, text);
            return;
        }
        char *escaped = malloc(n + percent + 1);
        if (!escaped) {
            log(in->host.componentEnvironment, name, status, category,
                "(a message with %% signs that could not be copied: out of memory)");
            return;
        }
        char *o = escaped;
        for (const char *c = text; *c; c++) {
            *o++ = *c;
            if (*c == '%') *o++ = '%';
        }
        *o = '\0';
        log(in->host.componentEnvironment, name, status, category, escaped);
        free(escaped);
    }
}

static void read_variables(Instance *in, const char *resources) {
    char path[PATH_MAX + 64], line[512];
    snprintf(path, sizeof path, "%s/%s", resources, VARIABLES_FILE);
    FILE *fp = fopen(path, "r");
    if (!fp) {
        trace("no %s: valueReferences are left to pythonfmu to check", path);
        return;
    }
    size_t cap = 0;
    while (fgets(line, sizeof line, fp)) {
        unsigned long vr;
        char type[16], causality[24], name[128];
        if (sscanf(line, "max_state_bytes %lu", &vr) == 1) {
            in->max_state_bytes = (size_t)vr;
            continue;
        }
        if (sscanf(line, "guid %63s", in->guid) == 1) continue;
        if (sscanf(line, "time_vr %lu", &vr) == 1) {
            in->has_time_vr = 1;
            in->time_vr = (fmi2ValueReference)vr;
            continue;
        }
        if (line[0] == '#' || sscanf(line, "%lu %15s %23s %127s", &vr, type, causality, name) != 4)
            continue;
        if (vr != in->n_vars) break;         /* the file lists them in order, from 0 */
        if (in->n_vars == cap) {
            cap = cap ? 2 * cap : 64;
            Variable *grown = realloc(in->vars, cap * sizeof *grown);
            if (!grown) break;
            in->vars = grown;
        }
        in->vars[in->n_vars].type = type[0];
        in->vars[in->n_vars].causality = causality[0];
        copy(in->vars[in->n_vars].name, sizeof in->vars[in->n_vars].name, name);
        in->n_vars++;
    }
    fclose(fp);
    size_t n = in->n_vars ? in->n_vars : 1;
    Held *h = &in->held;
    in->real_set = calloc(n, sizeof *in->real_set);
    in->real_seen = calloc(n, 1);
    h->known = calloc(n, 1);
    h->real = calloc(n, sizeof *h->real);
    h->integer = calloc(n, sizeof *h->integer);
    h->boolean = calloc(n, sizeof *h->boolean);
    h->string = calloc(n, sizeof *h->string);
    h->vr = calloc(n, sizeof *h->vr);
    h->at = calloc(n, sizeof *h->at);
    h->real_out = calloc(n, sizeof *h->real_out);
    h->integer_out = calloc(n, sizeof *h->integer_out);
    h->boolean_out = calloc(n, sizeof *h->boolean_out);
    h->string_out = calloc(n, sizeof *h->string_out);
    if (!in->real_set || !in->real_seen || !h->known || !h->real || !h->integer || !h->boolean
            || !h->string || !h->vr || !h->at || !h->real_out || !h->integer_out
            || !h->boolean_out || !h->string_out)
        in->n_vars = 0;
    trace("%zu variables from %s", in->n_vars, path);
}

static const char *type_name(char t) {
    return t == 'R' ? "Real" : t == 'I' ? "Integer" : t == 'B' ? "Boolean" : "String";
}

static fmi2Status refuse(Instance *in, const char *fmt, ...) {
    static __thread char msg[MSG_MAX];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    report(&in->host, in->name, fmi2Error, "%s", msg);
    return fmi2Error;
}

/* Every valueReference one of the FMU's, of the call's type; 0 (after logging) if not. */
static int check_vrs(Instance *in, const char *call, const fmi2ValueReference vr[], size_t n,
                     const void *values, char type) {
    if (n == 0) return 1;
    if (!vr || !values) {
        refuse(in, "%s: %s array is NULL for %zu variables", call, vr ? "the values'" :
               "the valueReference", n);
        return 0;
    }
    if (!in->vars) return 1;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= in->n_vars) {
            refuse(in, "%s: valueReference %u is not a variable of this FMU (its "
                   "valueReferences are 0 to %zu)", call, (unsigned)vr[i], in->n_vars - 1);
            return 0;
        }
        if (in->vars[vr[i]].type != type) {
            refuse(in, "%s: valueReference %u is %s, a %s variable; %s takes %s variables",
                   call, (unsigned)vr[i], in->vars[vr[i]].name,
                   type_name(in->vars[vr[i]].type), call, type_name(type));
            return 0;
        }
    }
    return 1;
}

static const char *vr_name(const Instance *in, fmi2ValueReference vr) {
    return in->vars && vr < in->n_vars ? in->vars[vr].name : "?";
}

/* The byte offset of the first invalid UTF-8 sequence in s, or -1. */
static long utf8_error(const unsigned char *s) {
    for (const unsigned char *p = s; *p;) {
        int n = *p < 0x80 ? 0 : (*p & 0xE0) == 0xC0 ? 1 : (*p & 0xF0) == 0xE0 ? 2
              : (*p & 0xF8) == 0xF0 ? 3 : -1;
        if (n < 0 || (n == 1 && *p < 0xC2)) return (long)(p - s);
        for (int k = 1; k <= n; k++)
            if ((p[k] & 0xC0) != 0x80) return (long)(p - s);
        p += n + 1;
    }
    return -1;
}

/* The status of a forwarded call: pythonfmu's, or the most severe the slave logged during
 * it (up to fmi2Error) if that is worse. fmi2Fatal stays: an exception ended the instance. */
static fmi2Status merged(Instance *in, fmi2Status status) {
    if (status == fmi2Fatal) in->fatal = 1;
    if (status == fmi2Fatal || status == fmi2Pending) return status;
    fmi2Status logged = in->logged > fmi2Error ? fmi2Error : in->logged;
    return logged > status ? logged : status;
}

/* ---- the values held for reads */
static int may_hold(const Instance *in, fmi2ValueReference vr) {
    char c = in->vars[vr].causality;
    return c == 'p' || c == 'i';
}

static void forget_held(Instance *in) {
    Held *h = &in->held;
    h->on = 0;
    if (!h->known) return;
    memset(h->known, 0, in->n_vars);
    for (size_t i = 0; i < in->n_vars; i++) {
        free(h->string[i]);
        h->string[i] = NULL;
    }
}

static void free_held(Instance *in) {
    Held *h = &in->held;
    if (h->string) forget_held(in);
    free(h->known); free(h->real); free(h->integer); free(h->boolean); free(h->string);
    free(h->vr); free(h->at); free(h->real_out); free(h->integer_out); free(h->boolean_out);
    free(h->string_out);
    memset(h, 0, sizeof *h);
}

/* After fmi2Fatal (a Python exception) pythonfmu has released its Python objects but kept
 * the pointers: a further call would use them, and its fmi2FreeInstance would release them
 * again. FMI allows no call after fmi2Fatal; a host that makes one gets fmi2Error, and
 * fmi2FreeInstance frees the loader's part only. */
#define INSTANCE(c)                                                                      \
    Instance *in = (Instance *)(c);                                                      \
    if (!in || !in->inner || !real_handle) return fmi2Error;                             \
    if (in->fatal) return refuse(in, "%s: a call on this instance returned fmi2Fatal "     \
                                 "(its message says why); FMI allows no further call: "  \
                                 "free it", __func__);                                   \
    in->logged = fmi2OK

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void free_categories(Instance *in) {
    for (size_t i = 0; i < in->n_categories; i++) free(in->categories[i]);
    free(in->categories);
    in->categories = NULL;
    in->n_categories = 0;
}

/* The loader's part of an instance, freed (pythonfmu's is freed, or never made). */
static void free_loader_part(Instance *in) {
    free_categories(in);
    free_held(in);
    free(in->vars);
    free(in->real_set);
    free(in->real_seen);
    free(in);
}

/* pythonfmu 0.7 passes the messages a Python call logged on to the host at the end of
 * every call but two: the slave's construction (fmi2Instantiate, fmi2Reset) and its
 * destruction. Messages still queued when the instance is freed are passed on from its
 * destructor through a logger already gone: fmi2Instantiate (or fmi2Reset) then
 * fmi2FreeInstance crashed the host. A read of no variables passes them on now. */
static fmi2Status flush_slave_log(Instance *in) {
    fmi2ValueReference vr = 0;
    fmi2Real value = 0.0;
    return real.GetReal(in->inner, &vr, 0, &value);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    /* pythonfmu builds C++ strings of these outside its error handling (a NULL aborts the
     * host) and takes any fmuType and GUID; the Reference FMUs refuse them (NULL) */
    if (!instanceName || !*instanceName || !fmuResourceLocation || !fmuGUID) {
        report(functions, instanceName, fmi2Error, "fmi2Instantiate: the %s is %s",
               !instanceName || !*instanceName ? "instance name" : !fmuResourceLocation ?
               "fmuResourceLocation" : "fmuGUID", instanceName && !*instanceName ? "empty" :
               "NULL");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        report(functions, instanceName, fmi2Error, "fmi2Instantiate: fmuType %d is not "
               "fmi2CoSimulation (%d): this FMU is for co-simulation only", (int)fmuType,
               (int)fmi2CoSimulation);
        return NULL;
    }
    pthread_mutex_lock(&load_lock);
    int ok = real_handle != NULL || load(fmuResourceLocation, functions, instanceName);
    pthread_mutex_unlock(&load_lock);
    if (!ok) return NULL;
    Instance *in = calloc(1, sizeof *in);
    if (!in) {
        report(functions, instanceName, fmi2Fatal, "fmi2Instantiate: out of memory");
        return NULL;
    }
    if (functions) in->host = *functions;
    in->relay = in->host;
    in->relay.logger = relay_logger;
    in->relay.componentEnvironment = in;
    in->logging_on = loggingOn == fmi2True;
    copy(in->name, sizeof in->name, instanceName ? instanceName : "");
    char resources[PATH_MAX];
    uri_to_path(fmuResourceLocation, resources, sizeof resources);
    read_variables(in, resources);
    if (in->guid[0] && strcmp(in->guid, fmuGUID) != 0) {
        report(functions, instanceName, fmi2Error, "fmi2Instantiate: fmuGUID %s is not this "
               "FMU's (%s, its modelDescription.xml): a modelDescription of another build?",
               fmuGUID, in->guid);
        free_loader_part(in);
        return NULL;
    }
    /* debug logging on in pythonfmu, so that every message reaches relay_logger */
    in->inner = real.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation,
                                 &in->relay, visible, fmi2True);
    if (!in->inner) {
        free_loader_part(in);
        return NULL;
    }
    flush_slave_log(in);
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in) return;
    if (in->inner && real.FreeInstance && !in->fatal) {
        flush_slave_log(in);
        real.FreeInstance(in->inner);
    }
    free_loader_part(in);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n,
                               const fmi2String categories[]) {
    INSTANCE(c);
    if (n > 0 && !categories)
        return refuse(in, "fmi2SetDebugLogging: the categories array is NULL for %zu "
                      "categories", n);
    free_categories(in);
    if (n > 0) {
        in->categories = calloc(n, sizeof *in->categories);
        if (!in->categories) return refuse(in, "fmi2SetDebugLogging: out of memory");
        for (size_t i = 0; i < n; i++) {
            in->categories[i] = strdup(categories[i] ? categories[i] : "");
            if (!in->categories[i]) return refuse(in, "fmi2SetDebugLogging: out of memory");
            in->n_categories = i + 1;
        }
    }
    in->logging_on = loggingOn == fmi2True;
    return fmi2OK;
}

/* A forwarded call whose status is merged with what the slave logged during it. */
#define FORWARD(name, params, args)                                                      \
    fmi2Status fmi2##name params {                                                       \
        INSTANCE(c);                                                                     \
        return merged(in, real.name args);                                               \
    }

FORWARD(SetupExperiment,
        (fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
         fmi2Boolean stopDefined, fmi2Real stop),
        (in->inner, tolDefined, tol, start, stopDefined, stop))
FORWARD(EnterInitializationMode, (fmi2Component c), (in->inner))
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    INSTANCE(c);
    fmi2Status status = merged(in, real.ExitInitializationMode(in->inner));
    if (status <= fmi2Warning) in->held.on = in->n_vars > 0;     /* parameters now fixed */
    return status;
}
FORWARD(Terminate, (fmi2Component c), (in->inner))

/* ---- FMU states. pythonfmu passes a NULL state or size on to Python (a SystemError:
 * fmi2Fatal, the instance released) or dereferences it, copies exactly `size` bytes into
 * the host's array whatever the state's size, and leaves the pointer fmi2FreeFMUstate
 * freed set (FMI 2.0 2.1.8: "returns a null pointer"), so that a host getting a state
 * again into the same variable had it freed a second time. */
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    INSTANCE(c);
    if (!s || !*s) return fmi2OK;              /* 2.1.8: a null pointer is ignored */
    in->sized_state = NULL;
    fmi2Status status = merged(in, real.FreeFMUstate(in->inner, s));
    *s = NULL;
    return status;
}

/* The size of a state's bytes; the last one asked for is kept, since a host asks for it
 * and then serialises the same state, and each costs a serialisation. */
static fmi2Status state_size(Instance *in, fmi2FMUstate s, size_t *size) {
    if (s == in->sized_state) {
        *size = in->sized_bytes;
        return fmi2OK;
    }
    fmi2Status status = merged(in, real.SerializedFMUstateSize(in->inner, s, size));
    if (status <= fmi2Warning) {
        in->sized_state = s;
        in->sized_bytes = *size;
    }
    return status;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    INSTANCE(c);
    if (!s || !size)
        return refuse(in, "fmi2SerializedFMUstateSize: the %s is NULL", s ? "size pointer" :
                      "state");
    return state_size(in, s, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size) {
    INSTANCE(c);
    if (!s || !b)
        return refuse(in, "fmi2SerializeFMUstate: the %s is NULL", s ? "byte array" : "state");
    size_t needed;
    fmi2Status status = state_size(in, s, &needed);
    if (status > fmi2Warning) return status;
    if (size != needed)
        return refuse(in, "fmi2SerializeFMUstate: the byte array has %zu bytes; this state "
                      "has %zu (fmi2SerializedFMUstateSize)", size, needed);
    return merged(in, real.SerializeFMUstate(in->inner, s, b, size));
}
FORWARD(GetDirectionalDerivative,
        (fmi2Component c, const fmi2ValueReference vu[], size_t nu,
         const fmi2ValueReference vk[], size_t nk, const fmi2Real dvk[], fmi2Real dvu[]),
        (in->inner, vu, nu, vk, nk, dvk, dvu))
FORWARD(SetRealInputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
         const fmi2Real v[]),
        (in->inner, vr, n, order, v))
FORWARD(GetRealOutputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
         fmi2Real v[]),
        (in->inner, vr, n, order, v))
FORWARD(CancelStep, (fmi2Component c), (in->inner))

/* Reset and SetFMUstate put the instance somewhere else: no discarded step to retry. */
static void forget_discard(Instance *in) {
    in->discarded = 0;
    in->wants_to_terminate = 0;
}

/* Passed on what the loader does not hold (all of it if it holds nothing now) and kept
 * what it may hold: one function for each of Real, Integer and Boolean. */
#define HELD_GETTER(name, type_t, letter, field, out)                                    \
    fmi2Status fmi2##name(fmi2Component c, const fmi2ValueReference vr[], size_t n,      \
                          type_t v[]) {                                                  \
        INSTANCE(c);                                                                     \
        if (!check_vrs(in, "fmi2" #name, vr, n, v, letter)) return fmi2Error;            \
        Held *h = &in->held;                                                             \
        if (!h->on || n > in->n_vars) return merged(in, real.name(in->inner, vr, n, v)); \
        size_t m = 0;                                                                    \
        for (size_t i = 0; i < n; i++) {                                                 \
            if (h->known[vr[i]]) {                                                       \
                v[i] = h->field[vr[i]];                                                  \
            } else {                                                                     \
                h->vr[m] = vr[i];                                                        \
                h->at[m++] = i;                                                          \
            }                                                                            \
        }                                                                                \
        if (m == 0) return fmi2OK;                                                       \
        fmi2Status status = merged(in, real.name(in->inner, h->vr, m, h->out));          \
        if (status > fmi2Warning) return status;                                         \
        for (size_t k = 0; k < m; k++) {                                                 \
            v[h->at[k]] = h->out[k];                                                     \
            if (may_hold(in, h->vr[k])) {                                                \
                h->field[h->vr[k]] = h->out[k];                                          \
                h->known[h->vr[k]] = 1;                                                  \
            }                                                                            \
        }                                                                                \
        return status;                                                                   \
    }

HELD_GETTER(GetReal, fmi2Real, 'R', real, real_out)
HELD_GETTER(GetInteger, fmi2Integer, 'I', integer, integer_out)
HELD_GETTER(GetBoolean, fmi2Boolean, 'B', boolean, boolean_out)

/* Strings as the others; those held are the loader's own copies. */
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[]) {
    INSTANCE(c);
    if (!check_vrs(in, "fmi2GetString", vr, n, v, 'S')) return fmi2Error;
    Held *h = &in->held;
    if (!h->on || n > in->n_vars) return merged(in, real.GetString(in->inner, vr, n, v));
    size_t m = 0;
    for (size_t i = 0; i < n; i++) {
        if (h->known[vr[i]]) {
            v[i] = h->string[vr[i]];
        } else {
            h->vr[m] = vr[i];
            h->at[m++] = i;
        }
    }
    if (m == 0) return fmi2OK;
    fmi2Status status = merged(in, real.GetString(in->inner, h->vr, m, h->string_out));
    if (status > fmi2Warning) return status;
    for (size_t k = 0; k < m; k++) {
        v[h->at[k]] = h->string_out[k];
        fmi2ValueReference j = h->vr[k];
        if (may_hold(in, j) && h->string_out[k] && !h->known[j]) {
            free(h->string[j]);
            h->string[j] = strdup(h->string_out[k]);
            h->known[j] = h->string[j] != NULL;
        }
    }
    return status;
}

fmi2Status fmi2Reset(fmi2Component c) {
    INSTANCE(c);
    fmi2Status status = merged(in, real.Reset(in->inner));
    if (status <= fmi2Warning) flush_slave_log(in);
    forget_discard(in);
    forget_held(in);
    if (in->real_seen) memset(in->real_seen, 0, in->n_vars);
    return status;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    INSTANCE(c);
    if (!s) return refuse(in, "fmi2SetFMUstate: the state is NULL");
    fmi2Status status = merged(in, real.SetFMUstate(in->inner, s));
    if (status <= fmi2Warning) forget_discard(in);
    forget_held(in);       /* its parameters and inputs may be others; read them again */
    return status;
}



/* A value set that the loader does not keep itself is read from pythonfmu next time. */
static void forget_set(Instance *in, const fmi2ValueReference vr[], size_t n) {
    if (!in->held.known) return;
    for (size_t i = 0; i < n; i++)
        if (vr[i] < in->n_vars) in->held.known[vr[i]] = 0;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) {
    INSTANCE(c);
    if (!check_vrs(in, "fmi2SetReal", vr, n, v, 'R')) return fmi2Error;
    fmi2Status status = merged(in, real.SetReal(in->inner, vr, n, v));
    if (status <= fmi2Warning) {
        for (size_t i = 0; i < n && in->real_seen; i++) {
            /* bit for bit: a NaN set again is the same input */
            if (vr[i] >= in->n_vars || !in->real_seen[vr[i]] ||
                memcmp(&in->real_set[vr[i]], &v[i], sizeof v[i]) != 0)
                in->changed = 1;
            if (vr[i] < in->n_vars) {
                in->real_set[vr[i]] = v[i];
                in->real_seen[vr[i]] = 1;
                if (in->held.on && in->vars[vr[i]].causality == 'i') {
                    in->held.real[vr[i]] = v[i];
                    in->held.known[vr[i]] = 1;
                }
            }
        }
        if (!in->real_seen) in->changed = 1;
    }
    return status;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[]) {
    INSTANCE(c);
    if (!check_vrs(in, "fmi2SetInteger", vr, n, v, 'I')) return fmi2Error;
    in->changed = 1;
    forget_set(in, vr, n);
    return merged(in, real.SetInteger(in->inner, vr, n, v));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[]) {
    INSTANCE(c);
    if (!check_vrs(in, "fmi2SetBoolean", vr, n, v, 'B')) return fmi2Error;
    for (size_t i = 0; i < n; i++) {
        if (v[i] != fmi2True && v[i] != fmi2False)
            return refuse(in, "fmi2SetBoolean: %s (valueReference %u) = %d is invalid: "
                          "expected fmi2True (1) or fmi2False (0)", vr_name(in, vr[i]),
                          (unsigned)vr[i], (int)v[i]);
    }
    in->changed = 1;
    forget_set(in, vr, n);
    return merged(in, real.SetBoolean(in->inner, vr, n, v));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[]) {
    INSTANCE(c);
    if (!check_vrs(in, "fmi2SetString", vr, n, v, 'S')) return fmi2Error;
    for (size_t i = 0; i < n; i++) {
        if (!v[i])
            return refuse(in, "fmi2SetString: %s (valueReference %u) = NULL is invalid: "
                          "expected a string", vr_name(in, vr[i]), (unsigned)vr[i]);
        long bad = utf8_error((const unsigned char *)v[i]);
        if (bad >= 0)
            return refuse(in, "fmi2SetString: %s (valueReference %u) is invalid: not UTF-8 "
                          "text (byte %ld is 0x%02x); expected a UTF-8 string",
                          vr_name(in, vr[i]), (unsigned)vr[i], bad,
                          (unsigned)((const unsigned char *)v[i])[bad]);
    }
    in->changed = 1;
    forget_set(in, vr, n);
    return merged(in, real.SetString(in->inner, vr, n, v));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    INSTANCE(c);
    int retried_unchanged = in->discarded && !in->changed && t == in->discard_t &&
                            h == in->discard_h;
    fmi2Status status = merged(in, real.DoStep(in->inner, t, h, noSetPrior));
    if (status == fmi2Discard) {
        in->discarded = 1;
        in->discard_t = t;
        in->discard_h = h;
        in->changed = 0;
        in->wants_to_terminate = retried_unchanged;
    } else if (status <= fmi2Warning) {
        forget_discard(in);
        in->held.on = in->n_vars > 0;    /* stepping: the parameters are fixed */
    }
    return status;
}

/* A state given for reuse (non-NULL *s): pythonfmu makes a new one and drops the pointer
 * to the given one, which FMI has it overwrite; freed here instead of leaking (a state is
 * up to the layout's 9.4 MB). */
static void free_replaced(Instance *in, fmi2Status status, fmi2FMUstate given,
                          fmi2FMUstate *s) {
    if (status <= fmi2Warning && given && *s != given) real.FreeFMUstate(in->inner, &given);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    INSTANCE(c);
    if (!s) return refuse(in, "fmi2GetFMUstate: the state pointer is NULL");
    in->sized_state = NULL;               /* a state freed here may come back at its address */
    fmi2FMUstate given = *s;
    fmi2Status status = merged(in, real.GetFMUstate(in->inner, s));
    free_replaced(in, status, given, s);
    return status;
}

/* Whether a state pythonfmu deserialised is the slave's refusal of the bytes, and why.
 * pythonfmu 0.7 releases its instance when the (static) _fmu_state_from_bytes raises and
 * returns fmi2Fatal, so the slave returns an object carrying the reason in `fmi2_refusal`
 * instead (vibscreen.fmu_state.RefusedBytes); the loader turns it into fmi2Error. */
static int refused_state(PyObject *state, char *out, size_t n) {
    int gil = py.GILStateEnsure();
    PyObject *why = py.GetAttrString(state, "fmi2_refusal");
    const char *s = why ? py.UnicodeAsUTF8(why) : NULL;
    if (why) snprintf(out, n, "%s", s ? s : "fmi2DeSerializeFMUstate refused the bytes "
                      "(the slave's reason is not text)");
    if (why) py.DecRef(why);
    py.ErrClear();                    /* no such attribute: a state */
    py.GILStateRelease(gil);
    return why != NULL;
}

/* Bytes beyond the largest state of the FMU's layout are refused before pythonfmu copies
 * and the slave parses them (a 60 MB JSON text took the host to 929 MB). */
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size,
                                   fmi2FMUstate *s) {
    INSTANCE(c);
    if (in->max_state_bytes && size > in->max_state_bytes)
        return refuse(in, "fmi2DeSerializeFMUstate: the serialised state has %zu bytes: "
                      "expected at most %zu, the largest state of this FMU's layout; refused "
                      "before it is read", size, in->max_state_bytes);
    if (!b || !s)
        return refuse(in, "fmi2DeSerializeFMUstate: the %s is NULL", b ? "state pointer" :
                      "byte array");
    in->sized_state = NULL;
    fmi2FMUstate given = *s;
    fmi2Status status = real.DeSerializeFMUstate(in->inner, b, size, s);
    char why[MSG_MAX];
    if (status == fmi2OK && *s && refused_state((PyObject *)*s, why, sizeof why)) {
        real.FreeFMUstate(in->inner, s);
        *s = given;                   /* the host's state, if it gave one to reuse, untouched */
        return refuse(in, "%s", why);
    }
    status = merged(in, status);
    free_replaced(in, status, given, s);
    return status;
}

/* ---- the status inquiries. FMI 2.0 (2.1.3, 4.2.3): a status the slave cannot give is
 * fmi2Discard; a NULL value is an illegal argument, fmi2Error. pythonfmu answered
 * fmi2GetStatus with fmi2Error, and its fmi2LastSuccessfulTime is the time it computes from
 * the doStep arguments: NaN before the first step, unchanged by fmi2SetFMUstate, and the
 * asked-for communication point of a step discarded for not starting at the FMU's time.
 * A slave that answers time_vr (variables.txt) gives its own time instead, and refuses it
 * (fmi2Error, its message naming the state) where FMI 2.0's state machine has no status
 * to inquire: before initialisation (the Reference FMUs' MASK_fmi2GetStatus). Every
 * inquiry reads it first, so that refusal comes before any other answer. */
static const char *status_kind_name(fmi2StatusKind s) {
    switch (s) {
    case fmi2DoStepStatus: return "fmi2DoStepStatus";
    case fmi2PendingStatus: return "fmi2PendingStatus";
    case fmi2LastSuccessfulTime: return "fmi2LastSuccessfulTime";
    case fmi2Terminated: return "fmi2Terminated";
    }
    return "not a status kind";
}

static fmi2Status inquiry(Instance *in, const char *call, fmi2StatusKind s, const void *v,
                          int answers, fmi2StatusKind answered, fmi2Real *time) {
    fmi2Real unused;
    if (!time) time = &unused;               /* an inquiry that does not answer the time */
    if (in->has_time_vr) {
        fmi2ValueReference vr = in->time_vr;
        fmi2Status status = merged(in, real.GetReal(in->inner, &vr, 1, time));
        if (status > fmi2Warning) return status;
    }
    if (!v) return refuse(in, "%s: the value pointer is NULL", call);
    if ((int)s < (int)fmi2DoStepStatus || (int)s > (int)fmi2Terminated)
        return refuse(in, "%s: status kind %d is not an fmi2StatusKind (expected %d to %d)",
                      call, (int)s, (int)fmi2DoStepStatus, (int)fmi2Terminated);
    if (answers && s == answered) return fmi2OK;
    report(&in->host, in->name, fmi2Discard, "%s: status kind %d (%s) is not available: "
           "fmi2DoStep runs synchronously (canRunAsynchronuously is false), and this FMU "
           "answers fmi2GetRealStatus(fmi2LastSuccessfulTime) and "
           "fmi2GetBooleanStatus(fmi2Terminated)", call, (int)s, status_kind_name(s));
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    INSTANCE(c);
    return inquiry(in, "fmi2GetStatus", s, v, 0, fmi2DoStepStatus, NULL);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    INSTANCE(c);
    return inquiry(in, "fmi2GetIntegerStatus", s, v, 0, fmi2DoStepStatus, NULL);
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    INSTANCE(c);
    return inquiry(in, "fmi2GetStringStatus", s, v, 0, fmi2DoStepStatus, NULL);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    INSTANCE(c);
    fmi2Real t;
    fmi2Status status = inquiry(in, "fmi2GetRealStatus", s, v, 1, fmi2LastSuccessfulTime, &t);
    if (status != fmi2OK) return status;
    if (!in->has_time_vr) return merged(in, real.GetRealStatus(in->inner, s, v));
    *v = t;
    return fmi2OK;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    INSTANCE(c);
    fmi2Real t;
    fmi2Status status = inquiry(in, "fmi2GetBooleanStatus", s, v, 1, fmi2Terminated, &t);
    if (status != fmi2OK) return status;
    *v = in->wants_to_terminate ? fmi2True : fmi2False;
    return fmi2OK;
}
