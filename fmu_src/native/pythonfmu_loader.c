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
    static char msg[MSG_MAX], escaped[2 * MSG_MAX];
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
                  status == fmi2Fatal ? "logStatusFatal" : "logStatusError", escaped);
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
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    pthread_mutex_lock(&load_lock);
    int ok = real_handle != NULL || load(fmuResourceLocation, functions, instanceName);
    pthread_mutex_unlock(&load_lock);
    if (!ok) return NULL;
    return real.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions,
                            visible, loggingOn);
}

void fmi2FreeInstance(fmi2Component c) {
    if (real.FreeInstance) real.FreeInstance(c);
}

/* An instance exists only if pythonfmu's binary is loaded: without it every call is an
 * error (a call on an instance that fmi2Instantiate did not return). */
#define FORWARD(name, params, args)                                                      \
    fmi2Status fmi2##name params {                                                       \
        if (!real.name) return fmi2Error;                                                \
        return real.name args;                                                           \
    }

FORWARD(SetDebugLogging,
        (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]),
        (c, on, n, categories))
FORWARD(SetupExperiment,
        (fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
         fmi2Boolean stopDefined, fmi2Real stop),
        (c, tolDefined, tol, start, stopDefined, stop))
FORWARD(EnterInitializationMode, (fmi2Component c), (c))
FORWARD(ExitInitializationMode, (fmi2Component c), (c))
FORWARD(Terminate, (fmi2Component c), (c))
FORWARD(Reset, (fmi2Component c), (c))
FORWARD(GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]),
        (c, vr, n, v))
FORWARD(GetInteger,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),
        (c, vr, n, v))
FORWARD(GetBoolean,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),
        (c, vr, n, v))
FORWARD(GetString,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),
        (c, vr, n, v))
FORWARD(SetReal,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]),
        (c, vr, n, v))
FORWARD(SetInteger,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
        (c, vr, n, v))
FORWARD(SetBoolean,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
        (c, vr, n, v))
FORWARD(SetString,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
        (c, vr, n, v))
FORWARD(GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))
FORWARD(FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size), (c, s, size))
FORWARD(SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size),
        (c, s, b, size))
FORWARD(DeSerializeFMUstate,
        (fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s), (c, b, size, s))
FORWARD(GetDirectionalDerivative,
        (fmi2Component c, const fmi2ValueReference vu[], size_t nu,
         const fmi2ValueReference vk[], size_t nk, const fmi2Real dvk[], fmi2Real dvu[]),
        (c, vu, nu, vk, nk, dvk, dvu))
FORWARD(SetRealInputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
         const fmi2Real v[]),
        (c, vr, n, order, v))
FORWARD(GetRealOutputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
         fmi2Real v[]),
        (c, vr, n, order, v))
FORWARD(DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior),
        (c, t, h, noSetPrior))
FORWARD(CancelStep, (fmi2Component c), (c))
FORWARD(GetStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Status *v), (c, s, v))
FORWARD(GetRealStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Real *v), (c, s, v))
FORWARD(GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Integer *v), (c, s, v))
FORWARD(GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v), (c, s, v))
FORWARD(GetStringStatus, (fmi2Component c, const fmi2StatusKind s, fmi2String *v), (c, s, v))
