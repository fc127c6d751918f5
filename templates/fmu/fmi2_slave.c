/* treegen's FMI 2.0 Co-Simulation wrapper: plain C, the same file for every tree (copied into each FMU as is).
 *
 * FMI 2.0 Co-Simulation wrapper around a treegen controller: boilerplate, the same code for every tree.
 * Everything model-specific (GUID, inputs, the output function) comes from config.h, which treegen writes per tree.
 *
 * The controller is a direct-feedthrough map: fmi2GetReal on the output evaluates the tree on the inputs
 * set last, so there is no one-step delay; fmi2DoStep only advances the time and accepts any step size >= 0
 * from the instance's own time (currentCommunicationPoint must be where the last step ended, or startTime).
 * The status functions (fmi2Get*Status) answer fmi2Discard: a step never fails or pends, so there is no status
 * to give (FMI 2.0, section 4.2.3); the instance stays usable.
 * Which function is legal in which state is the table CALL_RULES below (FMI 2.0, section 4.2.4). Any
 * fmi2Error is logged and puts the instance in the error state; a NULL instance gets fmi2Error; nothing crashes.
 * Built against the standard headers fmi2Functions.h, fmi2FunctionTypes.h, fmi2TypesPlatform.h (not shipped).
 */
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "config.h"
#include "fmi2Functions.h"

#define TIME_TOLERANCE 1e-9 /* relative, in fmi2DoStep's check of currentCommunicationPoint */

typedef enum {
    STATE_INSTANTIATED = 1u << 0,
    STATE_INITIALIZATION_MODE = 1u << 1,
    STATE_STEP_COMPLETE = 1u << 2,
    STATE_TERMINATED = 1u << 3,
    STATE_ERROR = 1u << 4
} InstanceState;
/* Step in progress, step failed and step canceled never occur: fmi2DoStep completes synchronously. */

#define ALL_STATES (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE | STATE_TERMINATED | STATE_ERROR)
#define AFTER_INIT (STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE | STATE_TERMINATED | STATE_ERROR)

typedef enum {
    FN_SET_DEBUG_LOGGING, FN_FREE_INSTANCE, FN_SETUP_EXPERIMENT, FN_ENTER_INITIALIZATION_MODE,
    FN_EXIT_INITIALIZATION_MODE, FN_TERMINATE, FN_RESET, FN_GET_REAL, FN_GET_INTEGER, FN_GET_BOOLEAN,
    FN_GET_STRING, FN_SET_REAL, FN_SET_INTEGER, FN_SET_BOOLEAN, FN_SET_STRING, FN_GET_FMU_STATE,
    FN_SET_FMU_STATE, FN_FREE_FMU_STATE, FN_SERIALIZED_FMU_STATE_SIZE, FN_SERIALIZE_FMU_STATE,
    FN_DESERIALIZE_FMU_STATE, FN_GET_DIRECTIONAL_DERIVATIVE, FN_SET_REAL_INPUT_DERIVATIVES,
    FN_GET_REAL_OUTPUT_DERIVATIVES, FN_DO_STEP, FN_CANCEL_STEP, FN_GET_STATUS, FN_GET_REAL_STATUS,
    FN_GET_INTEGER_STATUS, FN_GET_BOOLEAN_STATUS, FN_GET_STRING_STATUS, FN_COUNT
} FunctionId;

typedef struct {
    const char *name;
    unsigned legal_in; /* the states this function may be called in */
    int supported;     /* 0: declared unsupported in modelDescription.xml, always fmi2Error */
} CallRule;

static const CallRule CALL_RULES[FN_COUNT] = {
    /* name                               legal in                                            supported */
    {"fmi2SetDebugLogging",               ALL_STATES,                                         1},
    {"fmi2FreeInstance",                  ALL_STATES,                                         1},
    {"fmi2SetupExperiment",               STATE_INSTANTIATED,                                 1},
    {"fmi2EnterInitializationMode",       STATE_INSTANTIATED,                                 1},
    {"fmi2ExitInitializationMode",        STATE_INITIALIZATION_MODE,                          1},
    {"fmi2Terminate",                     STATE_STEP_COMPLETE,                                1},
    {"fmi2Reset",                         ALL_STATES,                                         1},
    {"fmi2GetReal",                       AFTER_INIT,                                         1},
    {"fmi2GetInteger",                    AFTER_INIT,                                         1},
    {"fmi2GetBoolean",                    AFTER_INIT,                                         1},
    {"fmi2GetString",                     AFTER_INIT,                                         1},
    {"fmi2SetReal",                       STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE, 1},
    {"fmi2SetInteger",                    STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE, 1},
    {"fmi2SetBoolean",                    STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE, 1},
    {"fmi2SetString",                     STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE, 1},
    {"fmi2GetFMUstate",                   ALL_STATES,                                         0},
    {"fmi2SetFMUstate",                   ALL_STATES,                                         0},
    {"fmi2FreeFMUstate",                  ALL_STATES,                                         0},
    {"fmi2SerializedFMUstateSize",        ALL_STATES,                                         0},
    {"fmi2SerializeFMUstate",             ALL_STATES,                                         0},
    {"fmi2DeSerializeFMUstate",           ALL_STATES,                                         0},
    {"fmi2GetDirectionalDerivative",      AFTER_INIT,                                         0},
    {"fmi2SetRealInputDerivatives",       STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE, 0},
    {"fmi2GetRealOutputDerivatives",      STATE_STEP_COMPLETE | STATE_TERMINATED | STATE_ERROR, 0},
    {"fmi2DoStep",                        STATE_STEP_COMPLETE,                                1},
    {"fmi2CancelStep",                    ALL_STATES,                                         0},
    {"fmi2GetStatus",                     STATE_STEP_COMPLETE | STATE_TERMINATED,             1},
    {"fmi2GetRealStatus",                 STATE_STEP_COMPLETE | STATE_TERMINATED,             1},
    {"fmi2GetIntegerStatus",              STATE_STEP_COMPLETE | STATE_TERMINATED,             1},
    {"fmi2GetBooleanStatus",              STATE_STEP_COMPLETE | STATE_TERMINATED,             1},
    {"fmi2GetStringStatus",               STATE_STEP_COMPLETE | STATE_TERMINATED,             1}
};

typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackFreeMemory free_memory;
    fmi2ComponentEnvironment environment;
    char *instance_name;
    unsigned state;
    fmi2Real time;
    fmi2Real inputs[MODEL_N_INPUTS];
} Instance;

static const fmi2Real INPUT_STARTS[MODEL_N_INPUTS] = MODEL_INPUT_STARTS;

static const char *state_name(unsigned state)
{
    switch (state) {
    case STATE_INSTANTIATED: return "instantiated";
    case STATE_INITIALIZATION_MODE: return "initialization mode";
    case STATE_STEP_COMPLETE: return "step complete";
    case STATE_TERMINATED: return "terminated";
    default: return "error";
    }
}

/* Format a message and hand it to the logger as a plain string: no '%' reaches a printf-style logger. */
static void log_message(fmi2CallbackLogger logger, fmi2ComponentEnvironment environment, const char *instance_name,
                        fmi2Status status, const char *format, ...)
{
    char text[512];
    size_t i;
    va_list args;
    if (logger == NULL) {
        return;
    }
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    for (i = 0; text[i] != '\0'; i++) {
        if (text[i] == '%') {
            text[i] = '?';
        }
    }
    logger(environment, instance_name != NULL ? instance_name : "?", status, "logStatusError", text);
}

#define FAIL(inst, ...) \
    (log_message((inst)->logger, (inst)->environment, (inst)->instance_name, fmi2Error, __VA_ARGS__), \
     (inst)->state = STATE_ERROR, fmi2Error)

/* The instance, if this call is legal for it now; otherwise NULL (after logging why). */
static Instance *enter(fmi2Component c, FunctionId fn)
{
    Instance *inst = (Instance *)c;
    const CallRule *rule = &CALL_RULES[fn];
    if (inst == NULL) {
        return NULL;
    }
    if ((rule->legal_in & inst->state) == 0u) {
        (void)FAIL(inst, "%s: not allowed in state %s", rule->name, state_name(inst->state));
        return NULL;
    }
    if (!rule->supported) {
        (void)FAIL(inst, "%s: not supported by this FMU (see its modelDescription.xml)", rule->name);
        return NULL;
    }
    return inst;
}

static int is_input(fmi2ValueReference vr)
{
    return vr >= MODEL_FIRST_INPUT_VR && vr - MODEL_FIRST_INPUT_VR < (fmi2ValueReference)MODEL_N_INPUTS;
}

/* Equal up to the rounding of a master that computes k * h where this instance summed k steps of h. */
static int same_time(fmi2Real a, fmi2Real b)
{
    fmi2Real scale = (a < 0.0 ? -a : a) > 1.0 ? (a < 0.0 ? -a : a) : 1.0;
    fmi2Real d = a - b;
    return (d < 0.0 ? -d : d) <= TIME_TOLERANCE * scale;
}

/* ---- lifecycle ------------------------------------------------------------------------------------ */

const char *fmi2GetTypesPlatform(void)
{
    return fmi2TypesPlatform;
}

const char *fmi2GetVersion(void)
{
    return fmi2Version;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Instance *inst;
    size_t length;
    int i;
    (void)fmuResourceLocation;
    (void)visible;
    (void)loggingOn; /* errors are always logged, and there is nothing else to log */
    if (functions == NULL || functions->logger == NULL) {
        return NULL; /* nowhere to report to */
    }
    if (functions->allocateMemory == NULL || functions->freeMemory == NULL) {
        log_message(functions->logger, functions->componentEnvironment, instanceName, fmi2Error,
                    "fmi2Instantiate: the callbacks allocateMemory and freeMemory must not be NULL");
        return NULL;
    }
    if (instanceName == NULL || instanceName[0] == '\0') {
        log_message(functions->logger, functions->componentEnvironment, instanceName, fmi2Error,
                    "fmi2Instantiate: instanceName must be a non-empty string");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        log_message(functions->logger, functions->componentEnvironment, instanceName, fmi2Error,
                    "fmi2Instantiate: %s supports Co-Simulation only", MODEL_IDENTIFIER_TEXT);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        log_message(functions->logger, functions->componentEnvironment, instanceName, fmi2Error,
                    "fmi2Instantiate: wrong GUID, expected %s (is the modelDescription.xml from another export?)",
                    MODEL_GUID);
        return NULL;
    }
    if (MODEL_SELF_TEST() != 0) { /* e.g. built with clang -fno-honor-nans, which no macro reveals */
        log_message(functions->logger, functions->componentEnvironment, instanceName, fmi2Error,
                    "fmi2Instantiate: this binary of %s does not compute its tree exactly (%d self-test probes "
                    "differ): rebuild it without -ffast-math, -ffinite-math-only or -fno-honor-nans",
                    MODEL_IDENTIFIER_TEXT, MODEL_SELF_TEST());
        return NULL;
    }
    inst = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    length = strlen(instanceName);
    if (inst != NULL) {
        inst->instance_name = (char *)functions->allocateMemory(length + 1, 1);
    }
    if (inst == NULL || inst->instance_name == NULL) {
        if (inst != NULL) {
            functions->freeMemory(inst);
        }
        log_message(functions->logger, functions->componentEnvironment, instanceName, fmi2Error,
                    "fmi2Instantiate: out of memory");
        return NULL;
    }
    memcpy(inst->instance_name, instanceName, length + 1);
    inst->logger = functions->logger;
    inst->free_memory = functions->freeMemory;
    inst->environment = functions->componentEnvironment;
    inst->state = STATE_INSTANTIATED;
    inst->time = 0.0;
    for (i = 0; i < MODEL_N_INPUTS; i++) {
        inst->inputs[i] = INPUT_STARTS[i];
    }
    return inst;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *inst = enter(c, FN_FREE_INSTANCE);
    if (inst == NULL) {
        return;
    }
    inst->free_memory(inst->instance_name);
    inst->free_memory(inst);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Instance *inst = enter(c, FN_SET_DEBUG_LOGGING);
    size_t i;
    if (inst == NULL) {
        return fmi2Error;
    }
    if (nCategories > 0 && categories == NULL) {
        return FAIL(inst, "fmi2SetDebugLogging: categories is NULL");
    }
    for (i = 0; i < nCategories; i++) {
        if (categories[i] == NULL || strcmp(categories[i], "logStatusError") != 0) {
            return FAIL(inst, "fmi2SetDebugLogging: unknown log category (the only one is logStatusError)");
        }
    }
    (void)loggingOn; /* errors are always logged, and there is nothing else to log */
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *inst = enter(c, FN_SETUP_EXPERIMENT);
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (inst == NULL) {
        return fmi2Error;
    }
    inst->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Instance *inst = enter(c, FN_ENTER_INITIALIZATION_MODE);
    if (inst == NULL) {
        return fmi2Error;
    }
    inst->state = STATE_INITIALIZATION_MODE;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Instance *inst = enter(c, FN_EXIT_INITIALIZATION_MODE);
    if (inst == NULL) {
        return fmi2Error;
    }
    inst->state = STATE_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    Instance *inst = enter(c, FN_TERMINATE);
    if (inst == NULL) {
        return fmi2Error;
    }
    inst->state = STATE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *inst = enter(c, FN_RESET);
    int i;
    if (inst == NULL) {
        return fmi2Error;
    }
    inst->state = STATE_INSTANTIATED;
    inst->time = 0.0;
    for (i = 0; i < MODEL_N_INPUTS; i++) {
        inst->inputs[i] = INPUT_STARTS[i];
    }
    return fmi2OK;
}

/* ---- values --------------------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    Instance *inst = enter(c, FN_GET_REAL);
    size_t i;
    if (inst == NULL) {
        return fmi2Error;
    }
    if (nvr > 0 && (vr == NULL || value == NULL)) {
        return FAIL(inst, "fmi2GetReal: vr[] or value[] is NULL");
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] != MODEL_OUTPUT_VR && !is_input(vr[i])) {
            return FAIL(inst, "fmi2GetReal: %u is not a value reference of this model", (unsigned)vr[i]);
        }
    }
    for (i = 0; i < nvr; i++) {
        value[i] = vr[i] == MODEL_OUTPUT_VR ? MODEL_OUTPUT(inst->inputs) : inst->inputs[vr[i] - MODEL_FIRST_INPUT_VR];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    Instance *inst = enter(c, FN_SET_REAL);
    size_t i;
    if (inst == NULL) {
        return fmi2Error;
    }
    if (nvr > 0 && (vr == NULL || value == NULL)) {
        return FAIL(inst, "fmi2SetReal: vr[] or value[] is NULL");
    }
    for (i = 0; i < nvr; i++) { /* check every reference before changing any input */
        if (vr[i] == MODEL_OUTPUT_VR) {
            return FAIL(inst, "fmi2SetReal: %u is the output %s and cannot be set", (unsigned)vr[i], MODEL_OUTPUT_NAME);
        }
        if (!is_input(vr[i])) {
            return FAIL(inst, "fmi2SetReal: %u is not a value reference of this model", (unsigned)vr[i]);
        }
    }
    for (i = 0; i < nvr; i++) {
        inst->inputs[vr[i] - MODEL_FIRST_INPUT_VR] = value[i];
    }
    return fmi2OK;
}

/* This model has Real variables only: the other types accept empty requests and refuse any reference. */
#define NO_VARIABLES_OF_TYPE(fn, type_name)                                                             \
    Instance *inst = enter(c, fn);                                                                       \
    (void)vr;                                                                                            \
    (void)value;                                                                                         \
    if (inst == NULL) {                                                                                  \
        return fmi2Error;                                                                                \
    }                                                                                                    \
    if (nvr > 0) {                                                                                       \
        return FAIL(inst, "%s: this model has no %s variables", CALL_RULES[fn].name, type_name);         \
    }                                                                                                    \
    return fmi2OK;

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    NO_VARIABLES_OF_TYPE(FN_GET_INTEGER, "Integer")
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    NO_VARIABLES_OF_TYPE(FN_GET_BOOLEAN, "Boolean")
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    NO_VARIABLES_OF_TYPE(FN_GET_STRING, "String")
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    NO_VARIABLES_OF_TYPE(FN_SET_INTEGER, "Integer")
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    NO_VARIABLES_OF_TYPE(FN_SET_BOOLEAN, "Boolean")
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    NO_VARIABLES_OF_TYPE(FN_SET_STRING, "String")
}

/* ---- stepping ------------------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *inst = enter(c, FN_DO_STEP);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (inst == NULL) {
        return fmi2Error;
    }
    if (!(communicationStepSize >= 0.0)) {
        return FAIL(inst, "fmi2DoStep: the communication step size must be a number >= 0");
    }
    if (!same_time(currentCommunicationPoint, inst->time)) {
        return FAIL(inst, "fmi2DoStep: currentCommunicationPoint %.17g is not this instance's time %.17g",
                    currentCommunicationPoint, inst->time);
    }
    inst->time = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}

/* ---- declared unsupported: each checks the state, logs and returns fmi2Error ---------------------------- */

#define UNSUPPORTED(fn)            \
    (void)enter(c, fn);            \
    return fmi2Error;

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    (void)FMUstate;
    UNSUPPORTED(FN_GET_FMU_STATE)
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    (void)FMUstate;
    UNSUPPORTED(FN_SET_FMU_STATE)
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    (void)FMUstate;
    UNSUPPORTED(FN_FREE_FMU_STATE)
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    (void)FMUstate;
    (void)size;
    UNSUPPORTED(FN_SERIALIZED_FMU_STATE_SIZE)
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    (void)FMUstate;
    (void)serializedState;
    (void)size;
    UNSUPPORTED(FN_SERIALIZE_FMU_STATE)
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    (void)serializedState;
    (void)size;
    (void)FMUstate;
    UNSUPPORTED(FN_DESERIALIZE_FMU_STATE)
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    UNSUPPORTED(FN_GET_DIRECTIONAL_DERIVATIVE)
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    UNSUPPORTED(FN_SET_REAL_INPUT_DERIVATIVES)
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    UNSUPPORTED(FN_GET_REAL_OUTPUT_DERIVATIVES)
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    UNSUPPORTED(FN_CANCEL_STEP)
}

/* ---- status: there is none to give (a step never pends or fails), so fmi2Discard, the instance unchanged ---- */

#define NO_STATUS(fn)                  \
    (void)s;                           \
    (void)value;                       \
    if (enter(c, fn) == NULL) {        \
        return fmi2Error;              \
    }                                  \
    return fmi2Discard;

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    NO_STATUS(FN_GET_STATUS)
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    NO_STATUS(FN_GET_REAL_STATUS)
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    NO_STATUS(FN_GET_INTEGER_STATUS)
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    NO_STATUS(FN_GET_BOOLEAN_STATUS)
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    NO_STATUS(FN_GET_STRING_STATUS)
}
