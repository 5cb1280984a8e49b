<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="@{name}" guid="@{guid}" description="@{description}"
  generationTool="fmu.py (esiac FMU wrapper generator)" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="@{name}" needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false"
    maxOutputDerivativeOrder="0" canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="fmu_@{name}.c"/>
      <File name="@{name}.c"/>
      <File name="@{name}_esiac.c"/>
    </SourceFiles>
  </CoSimulation>
@{unit_definitions}  <LogCategories>
    <Category name="logStatusError" description="errors (always reported)"/>
    <Category name="logStatusWarning" description="runtime faults (always reported)"/>
    <Category name="logEvents" description="calls and MES updates (debug logging)"/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stepSize="@{step}"/>
  <ModelVariables>
@{variables}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
@{outputs}
    </Outputs>
    <InitialUnknowns>
@{initial_unknowns}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
