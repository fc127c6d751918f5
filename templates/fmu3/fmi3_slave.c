/* treegen's FMI 3.0 Co-Simulation wrapper: plain C, the same file for every tree (copied into each FMU as is).
 *
 * Everything model-specific (instantiation token, inputs, the output function) comes from config.h, which
 * treegen writes per tree. The controller is a direct-feedthrough map: fmi3GetFloat64 on the output evaluates
 * the tree on the inputs set last, so there is no step of delay; fmi3DoStep only advances the time, from the
 * instance's own time (currentCommunicationPoint must be where the last step ended, or startTime).
 * Co-Simulation only, without Event Mode, early return, clocks, FMU states or derivatives.
 *
 * Which function is legal in which state is the table CALL_RULES below (FMI 3.0, section 4.2, the
 * Co-Simulation state machine restricted to the states this FMU has). An illegal call, a bad argument or an
 * unsupported function returns fmi3Error, is logged, and puts the instance in the error state, from which
 * fmi3Reset and fmi3FreeInstance lead out. A NULL instance gets fmi3Error; nothing crashes.
 * Built against the standard headers fmi3Functions.h, fmi3FunctionTypes.h, fmi3PlatformTypes.h (not shipped).
 */
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "config.h"
#include "fmi3Functions.h"

#define TIME_TOLERANCE 1e-9 /* relative, in fmi3DoStep's check of currentCommunicationPoint */

typedef enum {
    STATE_INSTANTIATED = 1u << 0,
    STATE_INITIALIZATION_MODE = 1u << 1,
    STATE_STEP_MODE = 1u << 2,
    STATE_TERMINATED = 1u << 3,
    STATE_ERROR = 1u << 4
} InstanceState;
/* Configuration, Event, Intermediate Update and Clock Activation Mode never occur: this FMU has no structural
 * parameters, no events, no intermediate updates and no clocks. */

#define ALL_STATES (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_MODE | STATE_TERMINATED | STATE_ERROR)
#define CAN_GET (STATE_INITIALIZATION_MODE | STATE_STEP_MODE | STATE_TERMINATED | STATE_ERROR)
#define CAN_SET (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_MODE)
#define NO_STATE 0u

typedef enum {
    FN_SET_DEBUG_LOGGING, FN_FREE_INSTANCE, FN_ENTER_INITIALIZATION_MODE, FN_EXIT_INITIALIZATION_MODE,
    FN_ENTER_EVENT_MODE, FN_TERMINATE, FN_RESET,
    FN_GET_FLOAT32, FN_GET_FLOAT64, FN_GET_INT8, FN_GET_UINT8, FN_GET_INT16, FN_GET_UINT16, FN_GET_INT32,
    FN_GET_UINT32, FN_GET_INT64, FN_GET_UINT64, FN_GET_BOOLEAN, FN_GET_STRING, FN_GET_BINARY, FN_GET_CLOCK,
    FN_SET_FLOAT32, FN_SET_FLOAT64, FN_SET_INT8, FN_SET_UINT8, FN_SET_INT16, FN_SET_UINT16, FN_SET_INT32,
    FN_SET_UINT32, FN_SET_INT64, FN_SET_UINT64, FN_SET_BOOLEAN, FN_SET_STRING, FN_SET_BINARY, FN_SET_CLOCK,
    FN_GET_NUMBER_OF_VARIABLE_DEPENDENCIES, FN_GET_VARIABLE_DEPENDENCIES,
    FN_GET_FMU_STATE, FN_SET_FMU_STATE, FN_FREE_FMU_STATE, FN_SERIALIZED_FMU_STATE_SIZE, FN_SERIALIZE_FMU_STATE,
    FN_DESERIALIZE_FMU_STATE, FN_GET_DIRECTIONAL_DERIVATIVE, FN_GET_ADJOINT_DERIVATIVE,
    FN_ENTER_CONFIGURATION_MODE, FN_EXIT_CONFIGURATION_MODE,
    FN_GET_INTERVAL_DECIMAL, FN_GET_INTERVAL_FRACTION, FN_GET_SHIFT_DECIMAL, FN_GET_SHIFT_FRACTION,
    FN_SET_INTERVAL_DECIMAL, FN_SET_INTERVAL_FRACTION, FN_SET_SHIFT_DECIMAL, FN_SET_SHIFT_FRACTION,
    FN_EVALUATE_DISCRETE_STATES, FN_UPDATE_DISCRETE_STATES,
    FN_ENTER_CONTINUOUS_TIME_MODE, FN_COMPLETED_INTEGRATOR_STEP, FN_SET_TIME, FN_SET_CONTINUOUS_STATES,
    FN_GET_CONTINUOUS_STATE_DERIVATIVES, FN_GET_EVENT_INDICATORS, FN_GET_CONTINUOUS_STATES,
    FN_GET_NOMINALS_OF_CONTINUOUS_STATES, FN_GET_NUMBER_OF_EVENT_INDICATORS, FN_GET_NUMBER_OF_CONTINUOUS_STATES,
    FN_ENTER_STEP_MODE, FN_GET_OUTPUT_DERIVATIVES, FN_DO_STEP, FN_ACTIVATE_MODEL_PARTITION, FN_COUNT
} FunctionId;

typedef struct {
    const char *name;
    unsigned legal_in; /* the states this function may be called in */
    int supported;     /* 0: not offered by this FMU (see modelDescription.xml), always fmi3Error */
} CallRule;

static const CallRule CALL_RULES[FN_COUNT] = {
    /* name                                       legal in                                     supported */
    {"fmi3SetDebugLogging",                       ALL_STATES,                                  1},
    {"fmi3FreeInstance",                          ALL_STATES,                                  1},
    {"fmi3EnterInitializationMode",               STATE_INSTANTIATED,                          1},
    {"fmi3ExitInitializationMode",                STATE_INITIALIZATION_MODE,                   1},
    {"fmi3EnterEventMode",                        NO_STATE,                                    0}, /* no Event Mode */
    {"fmi3Terminate",                             STATE_STEP_MODE,                             1},
    {"fmi3Reset",                                 ALL_STATES,                                  1},
    {"fmi3GetFloat32",                            CAN_GET,                                     1},
    {"fmi3GetFloat64",                            CAN_GET,                                     1},
    {"fmi3GetInt8",                               CAN_GET,                                     1},
    {"fmi3GetUInt8",                              CAN_GET,                                     1},
    {"fmi3GetInt16",                              CAN_GET,                                     1},
    {"fmi3GetUInt16",                             CAN_GET,                                     1},
    {"fmi3GetInt32",                              CAN_GET,                                     1},
    {"fmi3GetUInt32",                             CAN_GET,                                     1},
    {"fmi3GetInt64",                              CAN_GET,                                     1},
    {"fmi3GetUInt64",                             CAN_GET,                                     1},
    {"fmi3GetBoolean",                            CAN_GET,                                     1},
    {"fmi3GetString",                             CAN_GET,                                     1},
    {"fmi3GetBinary",                             CAN_GET,                                     1},
    {"fmi3GetClock",                              ALL_STATES,                                  0},
    {"fmi3SetFloat32",                            CAN_SET,                                     1},
    {"fmi3SetFloat64",                            CAN_SET,                                     1},
    {"fmi3SetInt8",                               CAN_SET,                                     1},
    {"fmi3SetUInt8",                              CAN_SET,                                     1},
    {"fmi3SetInt16",                              CAN_SET,                                     1},
    {"fmi3SetUInt16",                             CAN_SET,                                     1},
    {"fmi3SetInt32",                              CAN_SET,                                     1},
    {"fmi3SetUInt32",                             CAN_SET,                                     1},
    {"fmi3SetInt64",                              CAN_SET,                                     1},
    {"fmi3SetUInt64",                             CAN_SET,                                     1},
    {"fmi3SetBoolean",                            CAN_SET,                                     1},
    {"fmi3SetString",                             CAN_SET,                                     1},
    {"fmi3SetBinary",                             CAN_SET,                                     1},
    {"fmi3SetClock",                              ALL_STATES,                                  0},
    {"fmi3GetNumberOfVariableDependencies",       ALL_STATES,                                  0},
    {"fmi3GetVariableDependencies",               ALL_STATES,                                  0},
    {"fmi3GetFMUState",                           ALL_STATES,                                  0},
    {"fmi3SetFMUState",                           ALL_STATES,                                  0},
    {"fmi3FreeFMUState",                          ALL_STATES,                                  0},
    {"fmi3SerializedFMUStateSize",                ALL_STATES,                                  0},
    {"fmi3SerializeFMUState",                     ALL_STATES,                                  0},
    {"fmi3DeserializeFMUState",                   ALL_STATES,                                  0},
    {"fmi3GetDirectionalDerivative",              CAN_GET,                                     0},
    {"fmi3GetAdjointDerivative",                  CAN_GET,                                     0},
    {"fmi3EnterConfigurationMode",                STATE_INSTANTIATED | STATE_STEP_MODE,        0}, /* no structural parameters */
    {"fmi3ExitConfigurationMode",                 NO_STATE,                                    0},
    {"fmi3GetIntervalDecimal",                    ALL_STATES,                                  0},
    {"fmi3GetIntervalFraction",                   ALL_STATES,                                  0},
    {"fmi3GetShiftDecimal",                       ALL_STATES,                                  0},
    {"fmi3GetShiftFraction",                      ALL_STATES,                                  0},
    {"fmi3SetIntervalDecimal",                    ALL_STATES,                                  0},
    {"fmi3SetIntervalFraction",                   ALL_STATES,                                  0},
    {"fmi3SetShiftDecimal",                       ALL_STATES,                                  0},
    {"fmi3SetShiftFraction",                      ALL_STATES,                                  0},
    {"fmi3EvaluateDiscreteStates",                NO_STATE,                                    0},
    {"fmi3UpdateDiscreteStates",                  NO_STATE,                                    0},
    {"fmi3EnterContinuousTimeMode",               NO_STATE,                                    0}, /* Model Exchange */
    {"fmi3CompletedIntegratorStep",               NO_STATE,                                    0},
    {"fmi3SetTime",                               NO_STATE,                                    0},
    {"fmi3SetContinuousStates",                   NO_STATE,                                    0},
    {"fmi3GetContinuousStateDerivatives",         NO_STATE,                                    0},
    {"fmi3GetEventIndicators",                    NO_STATE,                                    0},
    {"fmi3GetContinuousStates",                   NO_STATE,                                    0},
    {"fmi3GetNominalsOfContinuousStates",         NO_STATE,                                    0},
    {"fmi3GetNumberOfEventIndicators",            NO_STATE,                                    0},
    {"fmi3GetNumberOfContinuousStates",           NO_STATE,                                    0},
    {"fmi3EnterStepMode",                         NO_STATE,                                    0}, /* only from Event Mode */
    {"fmi3GetOutputDerivatives",                  STATE_STEP_MODE | STATE_TERMINATED | STATE_ERROR, 0},
    {"fmi3DoStep",                                STATE_STEP_MODE,                             1},
    {"fmi3ActivateModelPartition",                NO_STATE,                                    0}  /* Scheduled Execution */
};

typedef struct {
    fmi3LogMessageCallback log_message;
    fmi3InstanceEnvironment environment;
    char *instance_name;
    unsigned state;
    fmi3Float64 time;
    fmi3Float64 inputs[MODEL_N_INPUTS];
} Instance;

static const fmi3Float64 INPUT_STARTS[MODEL_N_INPUTS] = MODEL_INPUT_STARTS;

static const char *state_name(unsigned state)
{
    switch (state) {
    case STATE_INSTANTIATED: return "Instantiated";
    case STATE_INITIALIZATION_MODE: return "Initialization Mode";
    case STATE_STEP_MODE: return "Step Mode";
    case STATE_TERMINATED: return "Terminated";
    default: return "error";
    }
}

/* Format a message and hand it to the importer's logMessage (if it gave one) as a plain string. */
static void log_error(fmi3LogMessageCallback log_message, fmi3InstanceEnvironment environment, const char *format, ...)
{
    char text[512];
    va_list args;
    if (log_message == NULL) {
        return;
    }
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    log_message(environment, fmi3Error, "logStatusError", text);
}

#define FAIL(inst, ...) \
    (log_error((inst)->log_message, (inst)->environment, __VA_ARGS__), (inst)->state = STATE_ERROR, fmi3Error)

/* The instance, if this call is legal for it now; otherwise NULL (after logging why and entering the error state). */
static Instance *enter(fmi3Instance c, FunctionId fn)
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

static int is_input(fmi3ValueReference vr)
{
    return vr >= MODEL_FIRST_INPUT_VR && vr - MODEL_FIRST_INPUT_VR < (fmi3ValueReference)MODEL_N_INPUTS;
}

/* Equal up to the rounding of an importer that computes k * h where this instance summed k steps of h. */
static int same_time(fmi3Float64 a, fmi3Float64 b)
{
    fmi3Float64 scale = (a < 0.0 ? -a : a) > 1.0 ? (a < 0.0 ? -a : a) : 1.0;
    fmi3Float64 d = a - b;
    return (d < 0.0 ? -d : d) <= TIME_TOLERANCE * scale;
}

static void set_start_values(Instance *inst)
{
    int i;
    for (i = 0; i < MODEL_N_INPUTS; i++) {
        inst->inputs[i] = INPUT_STARTS[i];
    }
    inst->time = 0.0;
}

/* ---- lifecycle ------------------------------------------------------------------------------------ */

const char *fmi3GetVersion(void)
{
    return fmi3Version;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    Instance *inst;
    size_t length;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn; /* errors are always logged, and there is nothing else to log */
    (void)earlyReturnAllowed; /* a step never returns early */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    if (instanceName == NULL || instanceName[0] == '\0') {
        log_error(logMessage, instanceEnvironment, "fmi3InstantiateCoSimulation: instanceName must be a non-empty string");
        return NULL;
    }
    if (instantiationToken == NULL || strcmp(instantiationToken, MODEL_GUID) != 0) {
        log_error(logMessage, instanceEnvironment,
                  "fmi3InstantiateCoSimulation: wrong instantiationToken, expected %s (is the modelDescription.xml "
                  "from another export?)", MODEL_GUID);
        return NULL;
    }
    if (MODEL_SELF_TEST() != 0) { /* e.g. built with clang -fno-honor-nans, which no macro reveals */
        log_error(logMessage, instanceEnvironment,
                  "fmi3InstantiateCoSimulation: this binary of %s does not compute its tree exactly (%d self-test "
                  "probes differ): rebuild it without -ffast-math, -ffinite-math-only or -fno-honor-nans",
                  MODEL_IDENTIFIER_TEXT, MODEL_SELF_TEST());
        return NULL;
    }
    if (eventModeUsed) {
        log_error(logMessage, instanceEnvironment,
                  "fmi3InstantiateCoSimulation: eventModeUsed, but this FMU has no Event Mode (hasEventMode=false)");
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        log_error(logMessage, instanceEnvironment,
                  "fmi3InstantiateCoSimulation: this FMU provides no intermediate updates");
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof(Instance));
    length = strlen(instanceName);
    if (inst != NULL) {
        inst->instance_name = (char *)calloc(length + 1, 1);
    }
    if (inst == NULL || inst->instance_name == NULL) {
        free(inst);
        log_error(logMessage, instanceEnvironment, "fmi3InstantiateCoSimulation: out of memory");
        return NULL;
    }
    memcpy(inst->instance_name, instanceName, length + 1);
    inst->log_message = logMessage;
    inst->environment = instanceEnvironment;
    inst->state = STATE_INSTANTIATED;
    set_start_values(inst);
    return inst;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    log_error(logMessage, instanceEnvironment, "fmi3InstantiateModelExchange: %s supports Co-Simulation only",
              MODEL_IDENTIFIER_TEXT);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    log_error(logMessage, instanceEnvironment, "fmi3InstantiateScheduledExecution: %s supports Co-Simulation only",
              MODEL_IDENTIFIER_TEXT);
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    Instance *inst = enter(instance, FN_FREE_INSTANCE);
    if (inst == NULL) {
        return;
    }
    free(inst->instance_name);
    free(inst);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    Instance *inst = enter(instance, FN_SET_DEBUG_LOGGING);
    size_t i;
    (void)loggingOn; /* errors are always logged, and there is nothing else to log */
    if (inst == NULL) {
        return fmi3Error;
    }
    if (nCategories > 0 && categories == NULL) {
        return FAIL(inst, "fmi3SetDebugLogging: categories is NULL");
    }
    for (i = 0; i < nCategories; i++) {
        if (categories[i] == NULL || strcmp(categories[i], "logStatusError") != 0) {
            return FAIL(inst, "fmi3SetDebugLogging: unknown log category (the only one is logStatusError)");
        }
    }
    return fmi3OK;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    Instance *inst = enter(instance, FN_ENTER_INITIALIZATION_MODE);
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (inst == NULL) {
        return fmi3Error;
    }
    inst->time = startTime;
    inst->state = STATE_INITIALIZATION_MODE;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    Instance *inst = enter(instance, FN_EXIT_INITIALIZATION_MODE);
    if (inst == NULL) {
        return fmi3Error;
    }
    inst->state = STATE_STEP_MODE;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    Instance *inst = enter(instance, FN_TERMINATE);
    if (inst == NULL) {
        return fmi3Error;
    }
    inst->state = STATE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    Instance *inst = enter(instance, FN_RESET);
    if (inst == NULL) {
        return fmi3Error;
    }
    inst->state = STATE_INSTANTIATED;
    set_start_values(inst);
    return fmi3OK;
}

/* ---- values --------------------------------------------------------------------------------------- */

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues)
{
    Instance *inst = enter(instance, FN_GET_FLOAT64);
    size_t i;
    if (inst == NULL) {
        return fmi3Error;
    }
    if (nValueReferences > 0 && (valueReferences == NULL || values == NULL)) {
        return FAIL(inst, "fmi3GetFloat64: valueReferences[] or values[] is NULL");
    }
    if (nValues != nValueReferences) { /* every variable here is a scalar */
        return FAIL(inst, "fmi3GetFloat64: nValues %u differs from nValueReferences %u (all variables are scalars)",
                    (unsigned)nValues, (unsigned)nValueReferences);
    }
    for (i = 0; i < nValueReferences; i++) {
        fmi3ValueReference vr = valueReferences[i];
        if (vr != MODEL_OUTPUT_VR && vr != MODEL_TIME_VR && !is_input(vr)) {
            return FAIL(inst, "fmi3GetFloat64: %u is not a value reference of this model", (unsigned)vr);
        }
    }
    for (i = 0; i < nValueReferences; i++) {
        fmi3ValueReference vr = valueReferences[i];
        values[i] = vr == MODEL_OUTPUT_VR ? MODEL_OUTPUT(inst->inputs)
                    : vr == MODEL_TIME_VR ? inst->time
                                          : inst->inputs[vr - MODEL_FIRST_INPUT_VR];
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues)
{
    Instance *inst = enter(instance, FN_SET_FLOAT64);
    size_t i;
    if (inst == NULL) {
        return fmi3Error;
    }
    if (nValueReferences > 0 && (valueReferences == NULL || values == NULL)) {
        return FAIL(inst, "fmi3SetFloat64: valueReferences[] or values[] is NULL");
    }
    if (nValues != nValueReferences) {
        return FAIL(inst, "fmi3SetFloat64: nValues %u differs from nValueReferences %u (all variables are scalars)",
                    (unsigned)nValues, (unsigned)nValueReferences);
    }
    for (i = 0; i < nValueReferences; i++) { /* check every reference before changing any input */
        if (valueReferences[i] == MODEL_OUTPUT_VR) {
            return FAIL(inst, "fmi3SetFloat64: %u is the output %s and cannot be set", (unsigned)valueReferences[i],
                        MODEL_OUTPUT_NAME);
        }
        if (valueReferences[i] == MODEL_TIME_VR) {
            return FAIL(inst, "fmi3SetFloat64: %u is the independent variable time and cannot be set",
                        (unsigned)valueReferences[i]);
        }
        if (!is_input(valueReferences[i])) {
            return FAIL(inst, "fmi3SetFloat64: %u is not a value reference of this model", (unsigned)valueReferences[i]);
        }
    }
    for (i = 0; i < nValueReferences; i++) {
        inst->inputs[valueReferences[i] - MODEL_FIRST_INPUT_VR] = values[i];
    }
    return fmi3OK;
}

/* This model has Float64 variables only: the other types accept empty requests and refuse any reference. */
#define NO_VARIABLES_OF_TYPE(fn, type_name)                                                                    \
    Instance *inst = enter(instance, fn);                                                                       \
    (void)valueReferences;                                                                                      \
    (void)values;                                                                                               \
    (void)nValues;                                                                                              \
    if (inst == NULL) {                                                                                         \
        return fmi3Error;                                                                                       \
    }                                                                                                           \
    if (nValueReferences > 0) {                                                                                 \
        return FAIL(inst, "%s: this model has no %s variables", CALL_RULES[fn].name, type_name);                \
    }                                                                                                           \
    return fmi3OK;

#define GETTER(Type, fn)                                                                                        \
    fmi3Status fmi3Get##Type(fmi3Instance instance, const fmi3ValueReference valueReferences[],                 \
                             size_t nValueReferences, fmi3##Type values[], size_t nValues)                      \
    {                                                                                                           \
        NO_VARIABLES_OF_TYPE(fn, #Type)                                                                         \
    }
#define SETTER(Type, fn)                                                                                        \
    fmi3Status fmi3Set##Type(fmi3Instance instance, const fmi3ValueReference valueReferences[],                 \
                             size_t nValueReferences, const fmi3##Type values[], size_t nValues)                \
    {                                                                                                           \
        NO_VARIABLES_OF_TYPE(fn, #Type)                                                                         \
    }

GETTER(Float32, FN_GET_FLOAT32)
GETTER(Int8, FN_GET_INT8)
GETTER(UInt8, FN_GET_UINT8)
GETTER(Int16, FN_GET_INT16)
GETTER(UInt16, FN_GET_UINT16)
GETTER(Int32, FN_GET_INT32)
GETTER(UInt32, FN_GET_UINT32)
GETTER(Int64, FN_GET_INT64)
GETTER(UInt64, FN_GET_UINT64)
GETTER(Boolean, FN_GET_BOOLEAN)
GETTER(String, FN_GET_STRING)
SETTER(Float32, FN_SET_FLOAT32)
SETTER(Int8, FN_SET_INT8)
SETTER(UInt8, FN_SET_UINT8)
SETTER(Int16, FN_SET_INT16)
SETTER(UInt16, FN_SET_UINT16)
SETTER(Int32, FN_SET_INT32)
SETTER(UInt32, FN_SET_UINT32)
SETTER(Int64, FN_SET_INT64)
SETTER(UInt64, FN_SET_UINT64)
SETTER(Boolean, FN_SET_BOOLEAN)
SETTER(String, FN_SET_STRING)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    (void)valueSizes;
    NO_VARIABLES_OF_TYPE(FN_GET_BINARY, "Binary")
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes;
    NO_VARIABLES_OF_TYPE(FN_SET_BINARY, "Binary")
}

/* ---- stepping ------------------------------------------------------------------------------------- */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    Instance *inst = enter(instance, FN_DO_STEP);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (inst == NULL) {
        return fmi3Error;
    }
    if (eventHandlingNeeded == NULL || terminateSimulation == NULL || earlyReturn == NULL || lastSuccessfulTime == NULL) {
        return FAIL(inst, "fmi3DoStep: an output argument (eventHandlingNeeded, terminateSimulation, earlyReturn, "
                          "lastSuccessfulTime) is NULL");
    }
    if (!(communicationStepSize >= 0.0)) {
        return FAIL(inst, "fmi3DoStep: the communication step size must be a number >= 0");
    }
    if (!same_time(currentCommunicationPoint, inst->time)) {
        return FAIL(inst, "fmi3DoStep: currentCommunicationPoint %.17g is not this instance's time %.17g",
                    currentCommunicationPoint, inst->time);
    }
    inst->time = currentCommunicationPoint + communicationStepSize;
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = inst->time;
    return fmi3OK;
}

/* ---- not offered by this FMU: each checks the state, logs and returns fmi3Error ------------------------- */

#define UNSUPPORTED(fn)              \
    (void)enter(instance, fn);       \
    return fmi3Error;

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    UNSUPPORTED(FN_ENTER_EVENT_MODE)
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)values;
    UNSUPPORTED(FN_GET_CLOCK)
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)values;
    UNSUPPORTED(FN_SET_CLOCK)
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference;
    (void)nDependencies;
    UNSUPPORTED(FN_GET_NUMBER_OF_VARIABLE_DEPENDENCIES)
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    UNSUPPORTED(FN_GET_VARIABLE_DEPENDENCIES)
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    (void)FMUState;
    UNSUPPORTED(FN_GET_FMU_STATE)
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    (void)FMUState;
    UNSUPPORTED(FN_SET_FMU_STATE)
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    (void)FMUState;
    UNSUPPORTED(FN_FREE_FMU_STATE)
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    (void)FMUState;
    (void)size;
    UNSUPPORTED(FN_SERIALIZED_FMU_STATE_SIZE)
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size)
{
    (void)FMUState;
    (void)serializedState;
    (void)size;
    UNSUPPORTED(FN_SERIALIZE_FMU_STATE)
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    (void)serializedState;
    (void)size;
    (void)FMUState;
    UNSUPPORTED(FN_DESERIALIZE_FMU_STATE)
}

#define DERIVATIVE_ARGUMENTS_UNUSED \
    (void)unknowns;                 \
    (void)nUnknowns;                \
    (void)knowns;                   \
    (void)nKnowns;                  \
    (void)seed;                     \
    (void)nSeed;                    \
    (void)sensitivity;              \
    (void)nSensitivity;

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    DERIVATIVE_ARGUMENTS_UNUSED
    UNSUPPORTED(FN_GET_DIRECTIONAL_DERIVATIVE)
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    DERIVATIVE_ARGUMENTS_UNUSED
    UNSUPPORTED(FN_GET_ADJOINT_DERIVATIVE)
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    UNSUPPORTED(FN_ENTER_CONFIGURATION_MODE)
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    UNSUPPORTED(FN_EXIT_CONFIGURATION_MODE)
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    UNSUPPORTED(FN_GET_INTERVAL_DECIMAL)
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    UNSUPPORTED(FN_GET_INTERVAL_FRACTION)
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    UNSUPPORTED(FN_GET_SHIFT_DECIMAL)
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    UNSUPPORTED(FN_GET_SHIFT_FRACTION)
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    UNSUPPORTED(FN_SET_INTERVAL_DECIMAL)
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    UNSUPPORTED(FN_SET_INTERVAL_FRACTION)
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    UNSUPPORTED(FN_SET_SHIFT_DECIMAL)
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    UNSUPPORTED(FN_SET_SHIFT_FRACTION)
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    UNSUPPORTED(FN_EVALUATE_DISCRETE_STATES)
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate;
    (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined;
    (void)nextEventTime;
    UNSUPPORTED(FN_UPDATE_DISCRETE_STATES)
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    UNSUPPORTED(FN_ENTER_CONTINUOUS_TIME_MODE)
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    UNSUPPORTED(FN_COMPLETED_INTEGRATOR_STEP)
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    UNSUPPORTED(FN_SET_TIME)
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates;
    (void)nContinuousStates;
    UNSUPPORTED(FN_SET_CONTINUOUS_STATES)
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates)
{
    (void)derivatives;
    (void)nContinuousStates;
    UNSUPPORTED(FN_GET_CONTINUOUS_STATE_DERIVATIVES)
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators)
{
    (void)eventIndicators;
    (void)nEventIndicators;
    UNSUPPORTED(FN_GET_EVENT_INDICATORS)
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates)
{
    (void)continuousStates;
    (void)nContinuousStates;
    UNSUPPORTED(FN_GET_CONTINUOUS_STATES)
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates)
{
    (void)nominals;
    (void)nContinuousStates;
    UNSUPPORTED(FN_GET_NOMINALS_OF_CONTINUOUS_STATES)
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    (void)nEventIndicators;
    UNSUPPORTED(FN_GET_NUMBER_OF_EVENT_INDICATORS)
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    (void)nContinuousStates;
    UNSUPPORTED(FN_GET_NUMBER_OF_CONTINUOUS_STATES)
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    UNSUPPORTED(FN_ENTER_STEP_MODE)
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    UNSUPPORTED(FN_GET_OUTPUT_DERIVATIVES)
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference;
    (void)activationTime;
    UNSUPPORTED(FN_ACTIVATE_MODEL_PARTITION)
}
