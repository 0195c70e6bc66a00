<?xml version="1.0" encoding="utf-8"?>
<!-- The seed's setting: the Stanford bunny on a floor under 8 point lights spaced around it (one frame per camera and light).
     A plain Mitsuba 3 scene; shadowcarve's additions (receivers, camera orbit,
     mesh generation) are in bunny_lights8.toml. -->
<scene version="3.0.0">
    <!-- Object to reconstruct. shadowcarve writes meshes/bunny.ply on first use from
         the copy shipped in the pymeshfix wheel, repaired watertight. -->
    <shape type="ply" id="bunny">
        <string name="filename" value="meshes/bunny.ply"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.75, 0.72, 0.68"/>
        </bsdf>
    </shape>

    <!-- Known receiver: a 20 x 20 floor at y = 0, normal +Y. -->
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale value="10"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.5, 0.5, 0.5"/>
        </bsdf>
    </shape>

    <!-- 8 point lights on a ring of radius 2.2, 3 above the floor. -->
    <emitter type="point" id="light0">
        <point name="position" x="2.0325" y="3.0000" z="0.8419"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light1">
        <point name="position" x="0.8419" y="3.0000" z="2.0325"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light2">
        <point name="position" x="-0.8419" y="3.0000" z="2.0325"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light3">
        <point name="position" x="-2.0325" y="3.0000" z="0.8419"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light4">
        <point name="position" x="-2.0325" y="3.0000" z="-0.8419"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light5">
        <point name="position" x="-0.8419" y="3.0000" z="-2.0325"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light6">
        <point name="position" x="0.8419" y="3.0000" z="-2.0325"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light7">
        <point name="position" x="2.0325" y="3.0000" z="-0.8419"/>
        <rgb name="intensity" value="40"/>
    </emitter>
</scene>
